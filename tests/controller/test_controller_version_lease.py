"""The service's version lease: one version at a time, shared by the holders of that version."""

from __future__ import annotations

import threading
import time

from uqvla.controller.version_lease import VersionLease


def _in_thread(lease: VersionLease, version: str, entered: list, leave: threading.Event):
    def hold() -> None:
        with lease.hold(version):
            entered.append(version)
            leave.wait(10)

    t = threading.Thread(target=hold)
    t.start()
    return t


def test_holders_of_one_version_share_it_and_another_version_waits_for_the_last() -> None:
    lease, entered = VersionLease(), []
    leave_a, leave_b = threading.Event(), threading.Event()
    a = _in_thread(lease, "v0", entered, leave_a)
    b = _in_thread(lease, "v0", entered, leave_b)
    deadline = time.monotonic() + 5
    while len(entered) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert entered == ["v0", "v0"]  # the second holder of v0 did not wait for the first
    leave_other = threading.Event()
    other = _in_thread(lease, "v1", entered, leave_other)
    leave_a.set()
    a.join(5)
    time.sleep(0.2)
    assert entered == ["v0", "v0"]  # v1 waits while anyone still holds v0
    assert lease.version == "v0"
    leave_b.set()
    b.join(5)
    deadline = time.monotonic() + 5
    while len(entered) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert entered == ["v0", "v0", "v1"]
    assert lease.version == "v1"
    leave_other.set()
    other.join(5)
    assert lease.version is None  # released by its last holder


def test_a_holder_that_raises_releases_the_lease() -> None:
    lease = VersionLease()
    try:
        with lease.hold("v0"):
            raise ValueError("stage failed")
    except ValueError:
        pass
    with lease.hold("v1"):  # would wait forever if v0 were still held
        assert lease.version == "v1"
