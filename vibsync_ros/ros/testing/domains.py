"""ROS_DOMAIN_IDs for tests: the user's own when ROS_DOMAIN_ID is set, else a free one from a range.

A free domain is held by an exclusive lock on a file (``<lock dir>/domain-<id>.lock``, flock): processes
that lease at the same time (pytest-xdist workers, two test runs on one host) never get the same
domain, and a process that dies releases its locks with it. Standard library only.
"""
from __future__ import annotations

import itertools
import os
import tempfile
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Windows: every lease there is the range's first free guess
    fcntl = None

RANGE_VARIABLE = "VIBSYNC_TEST_DOMAINS"
"""Environment variable with the range the kit leases from, ``first-last`` inclusive (e.g. ``120-150``)."""
LOCK_DIR_VARIABLE = "VIBSYNC_TEST_LOCK_DIR"
"""Environment variable with the folder of the lock files (default: <temp dir>/vibsync_ros-domains)."""
DEFAULT_RANGE = range(1, 102)
"""1..101: the domain ids ROS 2 calls safe on every platform (0 is the default domain of everything else)."""
MAX_DOMAIN_ID = 232
"""The largest domain id whose DDS ports fit in the UDP range."""

_STARTS = itertools.count()


def parse_range(text: str) -> range:
    """``'first-last'`` (inclusive) or a single id as a range; ValueError naming the allowed form."""
    first, dash, last = text.strip().partition("-")
    try:
        low, high = int(first), int(last if dash else first)
    except ValueError:
        raise ValueError(f"domain range {text!r}: expected 'first-last', e.g. '1-101'") from None
    if not 0 <= low <= high <= MAX_DOMAIN_ID:
        raise ValueError(f"domain range {text!r}: expected 0 <= first <= last <= {MAX_DOMAIN_ID}")
    return range(low, high + 1)


def user_domain_id() -> int | None:
    """The user's ROS_DOMAIN_ID, or None when it is not set (or empty)."""
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return None
    value = int(text)
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise ValueError(f"ROS_DOMAIN_ID = {value}: allowed [0, {MAX_DOMAIN_ID}]")
    return value


class DomainLease:
    """A domain id for one test (or session); ``release()`` (or the end of a ``with``) frees a leased one."""

    def __init__(self, domain_id: int, lock_file=None):
        self.domain_id = domain_id
        self._lock_file = lock_file

    @property
    def leased(self) -> bool:
        """True for a domain taken from the range, False for the user's own ROS_DOMAIN_ID."""
        return self._lock_file is not None

    def release(self) -> None:
        if self._lock_file is not None:
            self._lock_file.close()   # closing the file drops the flock
            self._lock_file = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"DomainLease({self.domain_id}, {'leased' if self.leased else 'ROS_DOMAIN_ID'})"


def lock_dir() -> Path:
    folder = Path(os.environ.get(LOCK_DIR_VARIABLE) or Path(tempfile.gettempdir()) / "vibsync_ros-domains")
    if not folder.is_dir():
        folder.mkdir(parents=True, exist_ok=True)
        try:
            folder.chmod(0o1777)   # shared by every user of the host, as the DDS domains are
        except OSError:
            pass
    return folder


def lease_domain(domains: range | str | None = None) -> DomainLease:
    """The user's ROS_DOMAIN_ID when set (not locked: namespaces keep twins apart), else a free domain of
    ``domains`` (default: $VIBSYNC_TEST_DOMAINS or 1-101), locked until released. RuntimeError when every
    domain of the range is held."""
    user = user_domain_id()
    if user is not None:
        return DomainLease(user)
    if domains is None or isinstance(domains, str):
        text = domains or os.environ.get(RANGE_VARIABLE)
        domains = parse_range(text) if text else DEFAULT_RANGE
    folder = lock_dir()
    start = (os.getpid() * 7 + next(_STARTS)) % len(domains)   # spread: a just-stopped test's domain rests
    for offset in range(len(domains)):
        domain_id = domains[(start + offset) % len(domains)]
        lock = _try_lock(folder / f"domain-{domain_id}.lock")
        if lock is not None:
            return DomainLease(domain_id, lock)
    raise RuntimeError(f"every ROS_DOMAIN_ID in {domains.start}-{domains.stop - 1} is held by another test "
                       f"process (locks in {folder}); widen the range with {RANGE_VARIABLE}=first-last")


def _try_lock(path: Path):
    """The open lock file when this process got the exclusive lock, else None."""
    handle = open(path, "a")  # noqa: SIM115 - held open: the lock lives as long as the file
    try:
        os.chmod(path, 0o666)
    except OSError:
        pass
    if fcntl is None:
        return handle
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return handle
