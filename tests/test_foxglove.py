"""The run live in Foxglove: a client written from the WebSocket protocol (el_foxglove.ws_client,
not the SDK) receives the run's channels while it goes, and decodes the scene with an independent
CDR reader (mcap_ros2, from the schema the server advertised); the shipped layout names only
topics a run serves and its bag holds."""
import json
import socket
import struct
import threading
import time

import pytest
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from conftest import SCENARIOS
from el_core.scene import World
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario
from el_foxglove.layout import run_layout, served, topics_of
from el_foxglove.ws_client import FoxgloveClient, watch
from sysutil import ROOT, el, el_popen, free_port, pause_leader, resume, wait_for_simulated_time

PAPER = load_scenario(SCENARIOS / "paper.yaml")
AGENTS = PAPER.agent_ids



def _decode(channel: dict, payload: bytes):
    schema = Schema(id=1, name=channel["schemaName"], encoding=channel["schemaEncoding"],
                    data=channel["schema"].encode())
    return DecoderFactory().decoder_for(channel["encoding"], schema)(payload)


def _channel(client: FoxgloveClient, topic: str) -> dict:
    return next(ch for ch in client.channels.values() if ch["topic"] == topic)


@pytest.mark.system
@pytest.mark.slow
def test_a_run_with_foxglove_serves_arms_errors_graphs_and_time_while_it_goes(tmp_path):
    port, out = free_port(), tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 3.0, "--out", out, "--foxglove", port)
    try:
        client, got = watch(port, 240)
    finally:
        text, _ = run.communicate(timeout=300)
    assert run.returncode == 0, text   # the bag is complete too: the launcher compares it with the nodes
    assert "time" in client.server_info["capabilities"]
    forwarded = json.loads((RunDir(out).report("foxglove_bridge")).read_text())["forwarded"]
    for i in AGENTS:
        for topic in (f"/el/agent_{i}/arm", f"/el/agent_{i}/errors"):
            ch = _channel(client, topic)
            assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg")
            # About 30 per simulated second; the first few go by before the client subscribes.
            assert len(got.get(topic, [])) > 45, (topic, len(got.get(topic, [])), forwarded, client.statuses)
    assert got.get("/el/topology")
    # The scene: both arms, the ghost, and the edges into agent 3 in force (paper graphs: some).
    arm_ch = _channel(client, "/el/agent_3/arm")
    scene = _decode(arm_ch, got["/el/agent_3/arm"][-1].payload)
    by_ns = {m.ns: m for m in scene.markers}
    assert set(by_ns) == {"arm", "leader_ghost", "G_A", "G_B"}
    assert {m.header.frame_id for m in scene.markers} == {"world"}
    base = World.for_reach(max(a.model.reach for a in PAPER.agents)).base(3)
    assert (by_ns["arm"].points[0].x, by_ns["arm"].points[0].y) == pytest.approx(base)
    drawn = [m for m in (by_ns["G_A"], by_ns["G_B"]) if m.action == 0]
    assert drawn and all(len(m.points) % 2 == 0 and m.points for m in drawn)
    # The errors: tracking and observer errors per joint, at the arm's step, small by t = 3 s.
    err_ch = _channel(client, "/el/agent_3/errors")
    last = _decode(err_ch, got["/el/agent_3/errors"][-1].payload)
    assert list(last.name) == ["tracking/joint1", "tracking/joint2", "estimation/joint1", "estimation/joint2"]
    assert max(abs(x) for x in last.position) < 0.5
    # Messages are logged at simulated time, and the server's clock is /clock's.
    stamps = [m.log_time_ns for m in got["/el/agent_3/errors"]]
    assert stamps == sorted(stamps) and 2.5e9 < stamps[-1] <= 3.0e9
    assert client.times and client.times == sorted(client.times) and client.times[-1] == 3_000_000_000
    # Never a sample stream.
    assert not [t for t in got if t.endswith(("/state", "/estimate"))]
    served_layout = json.loads((out / "foxglove-layout.json").read_text())
    assert served_layout == json.loads(run_layout(AGENTS, 2, World.for_reach(1.3).cell).to_json())


@pytest.mark.system
@pytest.mark.slow
def test_view_attaches_to_a_run_going_on_and_leaves_when_it_ends(tmp_path):
    port, out = free_port(), tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 5.0, "--out", out, "--stall-timeout", 600)
    try:
        wait_for_simulated_time(out, 0.5, timeout=120)
        # The run waits (its leader stopped) until the client is subscribed to every arm through
        # the viewer, however slow the machine.
        leader = pause_leader(out)
        assert leader is not None, "the run ended before the test"
        try:
            view = el_popen("view", out, "--port", port)
            _, got = watch(port, 240, once_subscribed=[f"/el/agent_{i}/arm" for i in AGENTS],
                           then=lambda: resume(leader))
        finally:
            resume(leader)
        view_text, _ = view.communicate(timeout=60)
    finally:
        text, _ = run.communicate(timeout=300)
    assert run.returncode == 0, text
    assert view.returncode == 0, view_text
    assert all(len(got.get(f"/el/agent_{i}/arm", [])) > 20 for i in AGENTS), {t: len(v) for t, v in got.items()}
    assert (out / "foxglove-layout.json").exists()
    # Once the run is over, there is nothing to attach to.
    res = el("view", out, "--port", port, timeout=60)
    assert res.returncode == 2 and "not going on" in res.stderr, res.stderr


def test_a_foxglove_port_that_is_taken_or_out_of_range_is_one_line_before_any_node(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        res = el("run", SCENARIOS / "paper.yaml", "--duration", 0.1, "--out", tmp_path / "a", "--foxglove",
                 busy.getsockname()[1], timeout=120)
    assert res.returncode == 1 and "--foxglove: port" in res.stderr and "cannot be served" in res.stderr, res.stderr
    assert not (tmp_path / "a" / "run.json").exists()
    res = el("run", SCENARIOS / "paper.yaml", "--foxglove", "70000", timeout=60)
    assert res.returncode == 2 and "--foxglove" in res.stderr and "1..65535" in res.stderr, res.stderr


def test_the_shipped_layout_is_the_paper_runs_and_names_only_served_topics():
    shipped = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    cell = World.for_reach(max(a.model.reach for a in PAPER.agents)).cell
    assert shipped == json.loads(run_layout(AGENTS, 2, cell).to_json())
    named = topics_of(shipped)
    assert {f"/el/agent_{i}/{t}" for i in AGENTS for t in ("arm", "errors")} | {"/el/topology"} <= named
    assert all(served(t) for t in named), named


@pytest.mark.system
def test_every_topic_of_the_layout_is_in_a_recorded_bag(lockstep_run):
    from rosbags.highlevel import AnyReader
    with AnyReader([RunDir(lockstep_run).bag]) as reader:
        recorded = {c.topic for c in reader.connections}
    named = topics_of(json.loads((ROOT / "docs" / "foxglove-layout.json").read_text()))
    # /el/events exists in deployed runs only (docs/protocol.md).
    assert named - {"/el/events"} <= recorded, named - recorded


def _silent_then_fragmented_server(listener: socket.socket, quiet_s: float) -> None:
    """A server of the protocol that advertises one channel, says nothing for ``quiet_s``, then
    sends one message in two fragments with a pause between their bytes, and closes."""
    conn, _ = listener.accept()
    with conn:
        request = b""
        while b"\r\n\r\n" not in request:
            request += conn.recv(4096)
        conn.sendall(b"HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                     b"Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n")
        advert = json.dumps({"op": "advertise", "channels": [{"id": 7, "topic": "/el/agent_1/arm", "encoding": "cdr",
                                                              "schemaName": "x", "schema": "", "schemaEncoding": "ros2msg"}]})
        conn.sendall(bytes([0x81, 126]) + struct.pack(">H", len(advert)) + advert.encode())
        subscribe = conn.recv(4096)
        assert subscribe, "the client did not subscribe"
        time.sleep(quiet_s)
        data = b"\x01" + struct.pack("<IQ", 7, 123) + b"payload"
        first, second = data[:5], data[5:]
        conn.sendall(bytes([0x02, len(first)]) + first)         # binary, not final
        frame = bytes([0x80, len(second)]) + second              # continuation, final
        conn.sendall(frame[:3])
        time.sleep(0.5)
        conn.sendall(frame[3:])
        conn.sendall(bytes([0x88, 2]) + struct.pack(">H", 1000))


def test_a_client_waits_through_a_silent_server_and_joins_fragments_across_its_waits():
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        quiet_s = FoxgloveClient.recv_timeout_s + 0.5
        server = threading.Thread(target=_silent_then_fragmented_server, args=(listener, quiet_s), daemon=True)
        server.start()
        ready = []
        client, got = watch(listener.getsockname()[1], 30, once_subscribed=["/el/agent_1/arm"],
                            then=lambda: ready.append(time.monotonic()))
        server.join(10)
    assert ready and client.subscribed == {7}
    assert [(m.subscription, m.log_time_ns, m.payload) for m in got["/el/agent_1/arm"]] == [(7, 123, b"payload")]
