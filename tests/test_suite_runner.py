"""scripts/el test's pytest command line: two workers for the suite or a tier, none where the
user chose (-n, --dist, -p no:xdist); and the `alone` marker keeps a test from running beside
another."""
import fcntl
from types import SimpleNamespace

import pytest

from conftest import _turn
from el_bringup.cli import suite


@pytest.mark.parametrize("args", [(), ("-k", "claims"), ("-m", "not slow"), ("-x",)])
def test_the_suite_and_its_selections_get_two_workers_each_module_on_one(args, monkeypatch):
    monkeypatch.setattr(suite.os, "cpu_count", lambda: 2)
    assert suite.workers(args) == ["-n", "2", "--dist", "loadgroup"]


@pytest.mark.parametrize("args", [("-n", "4"), ("-n0",), ("--numprocesses=3",), ("--dist", "load"), ("-p", "no:xdist")])
def test_a_user_who_chooses_the_workers_gets_what_they_chose(args, monkeypatch):
    monkeypatch.setattr(suite.os, "cpu_count", lambda: 2)
    assert suite.workers(args) == []


def test_a_single_core_runs_the_suite_in_one_process(monkeypatch):
    monkeypatch.setattr(suite.os, "cpu_count", lambda: 1)
    assert suite.workers(()) == []


def test_an_alone_test_excludes_every_other_and_the_others_share(tmp_path, monkeypatch):
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw0")
    config = SimpleNamespace(option=SimpleNamespace(basetemp=str(tmp_path / "popen-gw0")))
    lock = tmp_path / "el-tests.lock"

    def free(kind):
        with open(lock, "a") as fh:
            try:
                fcntl.flock(fh, kind | fcntl.LOCK_NB)
            except OSError:
                return False
            fcntl.flock(fh, fcntl.LOCK_UN)
            return True

    with _turn(config, alone=False):
        assert free(fcntl.LOCK_SH) and not free(fcntl.LOCK_EX)     # another worker's test may run beside
    with _turn(config, alone=True):
        assert not free(fcntl.LOCK_SH)                              # nothing else may
    assert free(fcntl.LOCK_EX)
