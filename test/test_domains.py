"""tools/domains.py: runs on one machine never share a ROS domain, and a left domain cools down first."""

import subprocess
import sys

import pytest

from coupled_ds_ros.tools import domains


@pytest.fixture
def lock_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(domains, "LOCK_DIR", tmp_path)
    monkeypatch.setattr(domains, "DOMAINS", range(100, 103))
    return tmp_path


def test_two_claims_never_get_the_same_domain(lock_dir):
    a, b, c = (domains.claim_domain(wait_s=0.0) for _ in range(3))
    assert len({a.domain_id, b.domain_id, c.domain_id}) == 3
    with pytest.raises(TimeoutError, match="no free ROS domain in 100–102"):
        domains.claim_domain(wait_s=0.0)  # all three held


def test_a_released_domain_is_not_handed_out_again_within_the_cool_down(lock_dir):
    held = [domains.claim_domain(wait_s=0.0) for _ in range(3)]
    held[0].release()
    with pytest.raises(TimeoutError):
        domains.claim_domain(cool_down_s=60.0, wait_s=0.0)
    again = domains.claim_domain(cool_down_s=0.0, wait_s=0.0)
    assert again.domain_id == held[0].domain_id


def test_the_domain_of_a_killed_holder_is_free_once_cooled_down(lock_dir, monkeypatch):
    monkeypatch.setattr(domains, "DOMAINS", range(100, 101))
    code = (f"import sys; sys.path.insert(0, {str(domains.__file__.rsplit('/', 3)[0])!r})\n"
            "from coupled_ds_ros.tools import domains\n"
            f"domains.LOCK_DIR = __import__('pathlib').Path({str(lock_dir)!r}); domains.DOMAINS = range(100, 101)\n"
            "c = domains.claim_domain(wait_s=0.0); print(c.domain_id, flush=True)\n"
            "import time; time.sleep(60)\n")  # fmt: skip
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "100"
        with pytest.raises(TimeoutError):
            domains.claim_domain(wait_s=0.0)
    finally:
        child.kill()
        child.wait(timeout=30)
    # never released (killed): the lock went with the process; the file was never marked as left
    assert domains.claim_domain(wait_s=0.0).domain_id == 100
