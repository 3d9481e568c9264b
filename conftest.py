"""What the test files share: the mark of the end-to-end runs (real training, whole processes,
signals and leftovers), which `FAST=1 python -m pytest -q` leaves out. What remains is the fast
suite, the one .ci/mutants.py runs against each of its one-line bugs."""

import os

import pytest


def pytest_configure(config):
    config.addinivalue_line("markers", "end_to_end: a real run or a whole process (FAST=1 skips)")


def pytest_collection_modifyitems(config, items):
    if os.environ.get("FAST") != "1":
        return
    skip = pytest.mark.skip(reason="an end-to-end run (FAST=1 skips it)")
    for item in items:
        if "end_to_end" in item.keywords:
            item.add_marker(skip)
