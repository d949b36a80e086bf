"""The OSC substep's arithmetic as one numba call, checked against numpy on first use.

`robosuite_osc_substep` already does robosuite's arithmetic without robosuite's Python around
it, but still as ~45 small numpy calls per substep (copies, fancy indexing, products, clips),
each costing about a microsecond of interpreter and dispatch time: ~1.3 ms of a 3.8-ms control
step, against ~2.4 ms for MuJoCo's and robosuite's compiled code. The kernel
(`robosuite_osc_kernel`) does the same operations in the same order inside one compiled
function, calling robosuite's own numba OSC functions (`orientation_error`, `opspace_matrices`,
`nullspace_torques`) directly. The in-between substeps run it, and so does the policy step
(`osc_policy_step`), around robosuite's own `set_goal` and bookkeeping.

Why it gives the same bits:
- elementwise arithmetic is IEEE in both (numba compiles without fast-math, so no products are
  fused into FMAs or sums reordered); the clips follow numpy's NaN rule;
- the matrix-vector products are `np.dot` in both, which numba hands to BLAS as numpy does;
- every array the OSC math reads has numpy's layout: the Jacobians and the mass matrix come out
  of robosuite's fancy indexing Fortran-ordered, and BLAS rounds differently on C-ordered copies
  of the same values, so they are built Fortran-ordered here too.

numba's `np.dot` calls scipy's BLAS, not numpy's own copy, so the two could differ on some
machine. `robosuite_osc_substep` therefore runs both paths on the first in-between substep of
every arm it sees (`_fused_matches`) and uses the kernel for that arm only where every output
and control came out equal bit for bit; `tests/sim/test_sim_robosuite_stepping.py` compares
whole episodes with robosuite's `env.step` on top.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np


@functools.cache
def fused_substep() -> Any:
    """The compiled kernel (None where numba or robosuite's jitted OSC functions are missing)."""
    try:
        from robosuite.utils.control_utils import (
            nullspace_torques,
            opspace_matrices,
            orientation_error,
        )
    except ImportError:
        return None
    if not all(
        hasattr(f, "py_func") for f in (nullspace_torques, opspace_matrices, orientation_error)
    ):
        return None  # robosuite's macros turned numba off: its functions are plain Python
    try:
        from uqvla_sim.envs.robosuite_osc_kernel import kernel
    except ImportError:  # numba without the BLAS it needs for np.dot (scipy)
        return None
    return kernel


# The controller's attributes the kernel's outputs become, in its return order.
CONTROLLER_OUTPUTS = (
    "ee_pos",
    "ee_ori_mat",
    "ee_pos_vel",
    "ee_ori_vel",
    "joint_pos",
    "joint_vel",
    "J_pos",
    "J_ori",
    "J_full",
    "mass_matrix",
    "torques",
)


def same_bits(a: tuple, b: tuple) -> bool:
    """Whether two output tuples hold equal arrays, bit for bit (NaNs and signed zeros included),
    with equal memory layouts."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        if x.shape != y.shape or x.dtype != y.dtype:
            return False
        if (
            x.flags.f_contiguous != y.flags.f_contiguous
            or x.flags.c_contiguous != y.flags.c_contiguous
        ):
            return False
        if x.tobytes() != y.tobytes():
            return False
    return True
