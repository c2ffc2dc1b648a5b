"""Replay analysis: from the bag alone to metrics, figures and a report."""
import base64
import io
import json
import math
import re
import shutil
from dataclasses import replace
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conftest import SCENARIOS
from el_analysis.recording import AnalysisError, read_recording
from el_analysis.report import analyse, compare
from el_bag.bag import BagWriter, qos_dict
from el_bringup.benchmarks.recording import write_reference_bag
from el_experiment.metrics import metrics, observer_tolerances
from el_experiment.reference import run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _close(a, b):
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and (math.isnan(a) or math.isinf(a)):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return abs(a - b) <= 1e-9


def test_lockstep_bag_gives_reference_metrics(lockstep_run):
    sc = load_scenario(SCENARIOS / "paper.yaml").with_duration(3.0)
    want = metrics(run_reference(sc), sc, "reference")
    got = analyse(lockstep_run, figures=False)
    assert got["problems"] == [] and got["truncated"] is None
    for key, values in want["per_second"].items():
        assert len(got["per_second"][key]) == len(values) == 3
        assert all(_close(a, b) for a, b in zip(got["per_second"][key], values)), key
    for key, value in want["summary"].items():
        assert _close(got["summary"][key], value), key
    assert [c["measured"] for c in got["claims"]] == pytest.approx([c["measured"] for c in want["claims"]],
                                                                    nan_ok=True, abs=1e-9)


def _synthetic_bag(run_dir: Path, duration: float = 2.0):
    """Known signals: agent i at q0 + c_i e^{-t} on joint 1, estimates off by d e^{-2t}, a +-A
    square-wave torque switching every 0.1 s; the leader at rest at the origin."""
    from el_msgs_shim import conventions as cv
    text = (SCENARIOS / "paper.yaml").read_text()
    sc = load_scenario(SCENARIOS / "paper.yaml").with_duration(duration)
    bag = BagWriter(RunDir(run_dir).bag)
    bag.add_metadata("el_scenario", {"path": str(SCENARIOS / "paper.yaml"), "yaml": text,
                                     "duration_s": repr(duration), "mode": "synthetic"})
    qos = [qos_dict("reliable", "volatile")]
    bag.add_topic("/el/leader/state", "sensor_msgs/msg/JointState", qos)
    ids = [a.agent_id for a in sc.agents]
    for i in ids:
        bag.add_topic(f"/el/agent_{i}/state", "sensor_msgs/msg/JointState", qos)
        bag.add_topic(f"/el/agent_{i}/estimate", "sensor_msgs/msg/JointState", qos)
    c = {i: 0.02 * i for i in ids}
    d, amp = 0.1, 3.0
    h = sc.period_s
    for k in range(sc.n_steps + 1):
        t = k * h
        t_ns = k * 1_000_000
        log = 1_700_000_000_000_000_000 + k * 2_000_000  # half real time
        bag.write("/el/leader/state", cv.encode_joint_bytes(0, t_ns, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)), log)
        for i in ids:
            tau = amp if (k // 100) % 2 == 0 else -amp
            bag.write(f"/el/agent_{i}/state", cv.encode_joint_bytes(i, t_ns, (c[i] * math.exp(-t), 0.0), (0.0, 0.0),
                                                                    (tau, tau)), log)
            bag.write(f"/el/agent_{i}/estimate", cv.encode_joint_bytes(i, t_ns, (d * math.exp(-2 * t), 0.0),
                                                                       (0.0, 0.0)), log)
    bag.close()
    return sc, c, d, amp


def test_synthetic_bag_gives_hand_computed_metrics(tmp_path):
    sc, c, d, amp = _synthetic_bag(tmp_path / "run")
    doc = analyse(tmp_path / "run", figures=False)
    stacked0 = math.sqrt(sum(v ** 2 for v in c.values()))
    tol_r, _ = observer_tolerances(sc)
    # the maximum over [k, k+1) of stacked * e^{-t} is at t = k
    assert doc["per_second"]["err_q_max"] == pytest.approx([stacked0, stacked0 * math.exp(-1)], rel=1e-12)
    assert doc["real_time_factor"] == pytest.approx(0.5, rel=1e-3)
    for col, (i, ci) in enumerate(c.items()):
        a = doc["per_agent"][f"agent_{i}"]
        settle = math.log(ci / 0.05) if ci > 0.05 else 0.0
        assert a["settle_time_s"] == pytest.approx(settle, abs=1.1e-3), i
        # ||r_hat - q0|| = d e^{-2t} falls to the agent's tolerance at ln(d / tol) / 2
        assert a["observer_tol_r"] == pytest.approx(tol_r[col])
        assert a["observer_convergence_s"] == pytest.approx(math.log(d / tol_r[col]) / 2, abs=1.1e-3)
        assert a["rms_torque"] == pytest.approx([amp, amp])
        # 2000 torque samples after sample 0, the sign flips every 100 steps: 19 flips in 1.999 s
        assert a["chattering_per_s"] == pytest.approx([19 / 1.999] * 2, rel=1e-6)
    assert doc["messages"]["/el/agent_3/state"] == 2001
    assert doc["problems"] == []


def test_gap_and_duplicate_are_reported(tmp_path):
    from el_msgs_shim import conventions as cv
    _sc, *_ = _synthetic_bag(tmp_path / "run", duration=1.0)
    src = tmp_path / "run" / "bag"
    # Rebuild with agent 2's state at k = 500..509 missing and k = 600 written twice.
    from mcap.reader import make_reader
    with open(src / "bag_0.mcap", "rb") as fh:
        items = [(c.topic, m.data, m.log_time) for _, c, m in make_reader(fh).iter_messages()]
    meta = {"path": str(SCENARIOS / "paper.yaml"), "yaml": (SCENARIOS / "paper.yaml").read_text(),
            "duration_s": "1.0", "mode": "synthetic"}
    shutil.rmtree(src)
    bag = BagWriter(src)
    bag.add_metadata("el_scenario", meta)
    for topic, data, log in items:
        bag.add_topic(topic, "sensor_msgs/msg/JointState", [qos_dict("reliable", "volatile")])
        k = cv.decode_joint_bytes(data, 0 if topic.startswith("/el/leader") else int(topic.split("_")[1][0]),
                                  topic.endswith("state")).stamp_ns // 1_000_000
        if topic == "/el/agent_2/state" and 500 <= k < 510:
            continue
        bag.write(topic, data, log)
        if topic == "/el/agent_2/state" and k == 600:
            bag.write(topic, data, log + 1)
    bag.close()
    rec = read_recording(tmp_path / "run")
    assert any("/el/agent_2/state: 10 samples missing: [0.5, 0.509] s" in p for p in rec.problems), rec.problems
    assert any("duplicate sample at t = 0.6 s" in p for p in rec.problems), rec.problems


def test_report_has_every_figure_embedded_its_tables_and_the_bags_counts(lockstep_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(RunDir(lockstep_run).bag, RunDir(run).bag)
    doc = analyse(run)
    out = run / "report"
    md = (out / "report.md").read_text()
    names = re.findall(r"!\[([^\]]+)\]\(([^)]+)\)", md)
    assert len(names) >= 5
    for _, name in names:
        data = (out / name).read_bytes()
        magic = b"GIF89a" if name.endswith(".gif") else PNG_MAGIC
        assert data.startswith(magic) and len(data) > 10_000, name
    # The animation: one frame per 0.25 s of the 3 s run, the arms drawn.
    with Image.open(out / "arms.gif") as gif:
        assert gif.n_frames == 13 and gif.size[0] > 600

    class Parse(HTMLParser):
        def __init__(self):
            super().__init__()
            self.images, self.headings, self.tables, self._h = [], [], 0, False

        def handle_starttag(self, tag, attrs):
            if tag == "img":
                self.images.append(dict(attrs))
            self.tables += tag == "table"
            self._h = tag in ("h1", "h2", "h3")

        def handle_data(self, data):
            if self._h:
                self.headings.append(data)
                self._h = False
    p = Parse()
    p.feed((out / "report.html").read_text())
    assert len(p.images) == len(names)
    for img in p.images:
        kind = "gif" if img["src"].startswith("data:image/gif;base64,") else "png"
        assert img["src"].startswith(f"data:image/{kind};base64,")
        with Image.open(io.BytesIO(base64.b64decode(img["src"].split(",", 1)[1]))) as pixels:
            assert pixels.format.lower() == kind and pixels.size[1] > 200 and pixels.size[0] > 400
    for title, _ in names:
        assert title in p.headings
    for heading in ("The paper's claims", "Per agent", "Messages per topic"):
        assert heading in p.headings
    assert p.tables >= 3
    assert "/el/agent_5/estimate" in md and "Real-time factor" in md
    assert json.loads(RunDir(out).metrics.read_text())["messages"] == doc["messages"]


def test_compare_names_the_largest_difference_per_agent_and_refuses_bad_inputs(lockstep_run, tmp_path):
    """Against the reference of the same run: zero everywhere (lockstep is bit for bit); against
    a run with mu = 4: each agent's largest difference as numpy finds it in the two series."""
    sc = load_scenario(SCENARIOS / "paper.yaml").with_duration(3.0)
    write_reference_bag(sc, run_reference(sc), tmp_path / "same" / "bag")
    same = compare(lockstep_run, tmp_path / "same")
    assert all(v == 0.0 for a in same["max_abs_difference"].values() for v in a.values())
    other = replace(sc, controller=replace(sc.controller, mu=4.0))
    ours, theirs = run_reference(sc), run_reference(other)
    write_reference_bag(other, theirs, tmp_path / "mu4" / "bag")
    cmp = compare(lockstep_run, tmp_path / "mu4")
    for c, a in enumerate(sc.agents):
        for name in ("q", "dq", "r_hat", "v_hat"):
            expect = float(np.nanmax(np.abs(getattr(ours, name)[:, c] - getattr(theirs, name)[:, c])))
            assert cmp["max_abs_difference"][f"agent_{a.agent_id}"][name] == expect
        assert cmp["max_abs_difference"][f"agent_{a.agent_id}"]["q"] > 1e-3
    with pytest.raises(AnalysisError, match="no bag"):
        read_recording(tmp_path)
    with pytest.raises(AnalysisError, match="not 'paper_mu4'"):
        read_recording(lockstep_run, expect_scenario="paper_mu4")


def test_truncated_bag_analyses_what_is_readable(lockstep_run, tmp_path):
    run = tmp_path / "run"
    (RunDir(run).bag).mkdir(parents=True)
    data = (RunDir(lockstep_run).bag / "bag_0.mcap").read_bytes()
    (RunDir(run).bag / "bag_0.mcap").write_bytes(data[: len(data) // 2])
    rec = read_recording(run)
    assert rec.truncated and "ends early" in rec.truncated
    assert any("samples missing" in p for p in rec.problems)
    got = np.nonzero(~np.isnan(rec.traj.q[:, 0, 0]))[0]
    assert got.size > 300 and got[0] == 0


def test_gain_run_finds_its_baseline_sibling(tmp_path):
    """paper_mu4 names paper.yaml as baseline: a sibling run of it is found and drawn against."""
    for name in ("paper", "paper_mu4", "paper_eps"):
        sc = load_scenario(SCENARIOS / f"{name}.yaml").with_duration(1.0)
        write_reference_bag(sc, run_reference(sc), tmp_path / RunDir(name).bag)
    doc = analyse(tmp_path / "paper_mu4")
    assert doc["baseline_run"] == str(tmp_path / "paper")
    assert doc["summary"]["mu"] == 4.0
    assert (tmp_path / "paper_mu4" / "report" / "against_baseline.png").read_bytes().startswith(PNG_MAGIC)
    side = tmp_path / "paper_mu4" / "report" / "claims_side_by_side.png"
    assert side.read_bytes().startswith(PNG_MAGIC)
    html = (tmp_path / "paper_mu4" / "report" / "report.html").read_text()
    assert "what claims 4 and 5 measure" in html
    # Nothing to compare a baseline run itself with.
    assert analyse(tmp_path / "paper", figures=False)["baseline_run"] is None
