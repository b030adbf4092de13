"""``--shard K/N`` (tests/conftest.py): the N parts are disjoint, together they are the
whole selection, and a bad value is a usage error."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FILES = ["tests/test_payload.py", "tests/test_shard.py", "tests/test_formats.py"]


def collect(*args) -> tuple[int, list[str]]:
    res = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                          "-p", "no:cacheprovider", *FILES, *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    ids = [ln for ln in res.stdout.splitlines() if "::" in ln]
    return res.returncode, ids


def test_parts_are_disjoint_and_complete():
    rc, everything = collect()
    assert rc == 0 and len(everything) > 10
    parts = []
    for k in (1, 2, 3):
        rc, ids = collect("--shard", f"{k}/3")
        assert rc == 0 and ids
        parts.append(ids)
    assert sorted(ids for part in parts for ids in part) == sorted(everything)
    assert len(set(parts[0]) | set(parts[1]) | set(parts[2])) == len(everything)
    assert abs(len(parts[0]) - len(parts[2])) <= 1


def test_bad_shard_is_a_usage_error():
    for bad in ("0/3", "4/3", "x", "1/0"):
        res = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                              "tests/test_payload.py", "--shard", bad], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
        assert res.returncode == 4, (bad, res.stdout, res.stderr)
        assert "--shard" in res.stderr
