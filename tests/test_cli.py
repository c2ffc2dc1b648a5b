"""The command line as a user types it: the demo drives the launcher library and the reference
run through their typed options, and prints every scenario's claims."""
import json

import pytest

from sysutil import el

pytestmark = pytest.mark.cli


def test_reference_demo_prints_each_scenarios_claims(tmp_path):
    res = el("demo", "--mode", "reference", "--duration", "1", "--out", tmp_path, timeout=240)
    assert res.returncode == 0, res.stdout + res.stderr
    for name in ("paper", "paper_mu4", "paper_eps"):
        assert f"{name}: reference run of 1 s in " in res.stdout
        doc = json.loads((tmp_path / name / "metrics.json").read_text())
        assert doc["scenario"] == name and doc["duration_s"] == 1.0
    # A 1 s cut reaches no claim's window: each is "n/a", none is judged.
    assert res.stdout.count("n/a (run ends before the claim's window)") >= 9
    assert res.stdout.rstrip().endswith(f"demo: runs are in {tmp_path}/; each run's report is RUN/report/report.html")
