"""ROS domains for runs that must not see each other on one machine (tests, fault suite, benchmarks).

Every node of this package faults when one of its inputs has a second publisher, so two runs on one
``ROS_DOMAIN_ID`` wreck each other: a test in one pytest session sees the nodes of a test in another as
second sources. And a participant that died without saying goodbye (SIGKILL) keeps its endpoints in the
others' discovery until its lease runs out (Fast DDS: 20 s by default), so a domain is not clean again the
moment a run leaves it.

:func:`claim_domain` hands out a domain of :data:`DOMAINS` that no other run on this machine holds (an
``flock`` on a file per domain in :data:`LOCK_DIR`, released by the kernel even when the holder dies) and
that no run has left within the last ``cool_down_s``. Runs that do not claim (a user's own
``ROS_DOMAIN_ID``) should stay below 100.
"""

from __future__ import annotations

import fcntl
import os
import random
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO

#: Domains handed out: 100 … 232 (Fast DDS's default port mapping allows domain IDs up to 232).
DOMAINS = range(100, 233)
LOCK_DIR = Path(tempfile.gettempdir()) / "coupled_ds_ros_domains"
#: s; a domain left less long ago than this is not handed out (Fast DDS's default lease is 20 s).
COOL_DOWN_S = 22.0
_RELEASED = b"released\n"


@dataclass
class DomainClaim:
    """A domain held by this process until :meth:`release` (or its death)."""

    domain_id: int
    _file: IO[bytes]

    def release(self) -> None:
        """Leave the domain; its file's mtime starts the cool-down."""
        if self._file.closed:
            return
        self._file.seek(0)
        self._file.truncate()
        self._file.write(_RELEASED)
        self._file.flush()
        fcntl.flock(self._file, fcntl.LOCK_UN)
        self._file.close()


def _try(domain_id: int, cool_down_s: float) -> DomainClaim | None:
    f = open(LOCK_DIR / str(domain_id), "a+b")  # held open: the lock lives with the file
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        return None
    st = os.fstat(f.fileno())
    if st.st_size and time.time() - st.st_mtime < cool_down_s:  # left too recently
        fcntl.flock(f, fcntl.LOCK_UN)
        f.close()
        return None
    return DomainClaim(domain_id, f)


def claim_domain(cool_down_s: float = COOL_DOWN_S, wait_s: float = 600.0, seed: int | None = None) -> DomainClaim:
    """Claim a free, cooled-down domain of :data:`DOMAINS`; wait (polling every 0.5 s) while none is.

    Raises:
        TimeoutError: none was free within ``wait_s`` (s).
    """
    LOCK_DIR.mkdir(exist_ok=True)
    order = list(DOMAINS)
    random.Random(os.getpid() if seed is None else seed).shuffle(order)
    deadline = time.monotonic() + wait_s
    while True:
        for domain_id in order:
            claim = _try(domain_id, cool_down_s)
            if claim is not None:
                return claim
        if time.monotonic() > deadline:
            raise TimeoutError(f"no free ROS domain in {DOMAINS.start}–{DOMAINS.stop - 1} for {wait_s:g} s "
                               f"(locks in {LOCK_DIR})")  # fmt: skip
        time.sleep(0.5)
