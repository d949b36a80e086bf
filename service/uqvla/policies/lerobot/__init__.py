"""LeRobot flow-matching policies (SmolVLA) as uqvla ensemble members.

Importing this package registers the member kind "lerobot.smolvla" with uqvla.ensemble, so an
``ensemble.json`` can name LeRobot checkpoint folders:

    {"version": "v1", "members": [{"kind": "lerobot.smolvla", "path": "member_0"}, ...]}
"""

from __future__ import annotations

from uqvla.policies.lerobot.checkpoint import (
    LoadedSmolVLA,
    load_smolvla_checkpoint,
    save_smolvla_checkpoint,
)
from uqvla.policies.lerobot.member import (
    KIND,
    SmolVLAContext,
    SmolVLAMember,
    load_smolvla_member,
    save_smolvla_member,
)


def _register() -> None:
    from uqvla.ensemble import register_member_kind

    register_member_kind(KIND, load_smolvla_member, save_smolvla_member)


_register()

__all__ = [
    "KIND",
    "LoadedSmolVLA",
    "SmolVLAContext",
    "SmolVLAMember",
    "load_smolvla_checkpoint",
    "load_smolvla_member",
    "save_smolvla_checkpoint",
    "save_smolvla_member",
]
