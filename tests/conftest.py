"""``--shard K/N``: run only the K-th of N disjoint parts of the selected tests, so that
a long sweep (``make long SHARD=2/4``) can be split across machines; on one machine,
``-n`` (pytest-xdist) splits it across processes.

The parts are made from the sorted test ids (round robin over them), so every machine
computes the same split whatever order it collects in, and the N parts together are
exactly the tests the same command without ``--shard`` runs.
"""

from __future__ import annotations

import re

import pytest


def pytest_addoption(parser):
    parser.addoption("--shard", default=None, metavar="K/N",
                     help="run only part K of N (1 <= K <= N) of the selected tests")


def _shard(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"(\d+)/(\d+)", text)
    if m is None or not 1 <= int(m.group(1)) <= int(m.group(2)):
        raise pytest.UsageError(f"--shard: expected K/N with 1 <= K <= N, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def pytest_configure(config):
    text = config.getoption("--shard")
    if text is not None:
        config._visaplus_shard = _shard(text)


def pytest_collection_modifyitems(config, items):
    shard = getattr(config, "_visaplus_shard", None)
    if shard is None:
        return
    k, n = shard
    order = sorted(range(len(items)), key=lambda i: items[i].nodeid)
    keep = {i for rank, i in enumerate(order) if rank % n == k - 1}
    deselected = [it for i, it in enumerate(items) if i not in keep]
    items[:] = [it for i, it in enumerate(items) if i in keep]
    if deselected:
        config.hook.pytest_deselected(items=deselected)
