"""The launcher's view of its nodes' pauses (el_bringup.supervision.pauses): which node was stopped past its
discovery lease, read from /proc as the kernel writes it."""
import time
from pathlib import Path

from el_bringup.supervision.pauses import PauseWatch, process_state, scheduled_s


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _set_state(proc: Path, pid: int, state: str, comm: str = "python3") -> None:
    (proc / str(pid)).mkdir(parents=True, exist_ok=True)
    (proc / str(pid) / "stat").write_text(f"{pid} ({comm}) {state} 1 {pid} {pid} 0 -1 4194560 0 0\n")


def test_process_state_reads_past_a_command_name_with_spaces_and_parentheses(tmp_path):
    _set_state(tmp_path, 7, "T", comm="el (agent) 3")
    assert process_state(7, tmp_path) == "T"
    assert process_state(8, tmp_path) is None
    assert process_state(1) in set("RSDZTtIWXP")   # this machine's own init, as the kernel says


def test_a_node_stopped_past_the_lease_becomes_a_suspect_once_it_runs_again(tmp_path):
    clock = Clock()
    watch = PauseWatch(lease_s=3.0, clock=clock, proc=tmp_path, own_time=lambda: None)
    pids = {"agent_1": 11, "agent_2": 12}
    _set_state(tmp_path, 11, "S")
    _set_state(tmp_path, 12, "S")
    assert watch.poll(pids) == {}
    _set_state(tmp_path, 11, "T")       # SIGSTOP
    _set_state(tmp_path, 12, "t")       # a debugger's stop
    for _ in range(40):
        clock.t += 0.1
        assert watch.poll(pids) == {}
    assert watch.stopped == {"agent_1", "agent_2"}
    _set_state(tmp_path, 11, "R")       # SIGCONT after about 4 s
    clock.t += 0.1
    new = watch.poll(pids)
    assert set(new) == {"agent_1"} and 3.9 < new["agent_1"] < 4.2 and watch.continued_at == clock.t
    assert watch.stopped == {"agent_2"} and set(watch.suspects) == {"agent_1"}
    watch.forget("agent_1")
    assert watch.suspects == {}


def test_a_short_pause_is_not_suspect_and_a_stalled_launcher_suspects_every_node(tmp_path):
    clock = Clock()
    watch = PauseWatch(lease_s=3.0, clock=clock, proc=tmp_path, own_time=lambda: 1.0)
    pids = {"leader": 21, "recorder": 22}
    for pid in pids.values():
        _set_state(tmp_path, pid, "S")
    watch.poll(pids)
    _set_state(tmp_path, 21, "T")
    clock.t += 2.0
    watch.poll(pids)
    _set_state(tmp_path, 21, "S")
    clock.t += 0.1
    assert watch.poll(pids) == {} and watch.suspects == {}
    # The launcher itself did not poll for 5 s, and did not run meanwhile (its process group
    # stopped): every node may have been stopped as long.
    clock.t += 5.0
    assert set(watch.poll(pids)) == {"leader", "recorder"} and watch.starved_s == 0.0
    # A node gone from the run is forgotten.
    _set_state(tmp_path, 21, "T")
    watch.poll(pids)
    watch.poll({"recorder": 22})
    assert watch.stopped == set()


def test_a_repair_is_one_span_from_the_pause_to_the_restart_in_the_figures():
    from el_analysis.recording import event_spans
    events = [{"kind": "repair", "target": "agent_4", "t_s": 1.2}, {"kind": "died", "target": "agent_4", "t_s": 1.2},
              {"kind": "restart", "target": "agent_4", "t_s": 1.2}, {"kind": "died", "target": "agent_2", "t_s": 1.5}]
    assert event_spans(events, 2.0) == [("repair", "agent_4", 1.2, 1.2), ("died", "agent_2", 1.5, 2.0)]


def test_the_lease_is_read_from_the_profile_a_run_uses(tmp_path):
    from el_bringup.project import locate
    from el_bringup.supervision.pauses import LEASE_S
    from el_bringup.supervision.processes import FASTDDS_DEFAULT_LEASE_S, lease_of
    config = locate().fastdds_profile().parent
    assert lease_of(config / "fastdds.xml") == LEASE_S == lease_of(config / "fastdds_network.xml")
    assert lease_of(config / "fastdds_hosts.xml") == 5.0
    bare = tmp_path / "bare.xml"
    bare.write_text('<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles/></dds>')
    assert lease_of(bare) == FASTDDS_DEFAULT_LEASE_S


def test_a_launcher_that_only_waited_for_a_cpu_suspects_no_node_and_says_it_was_starved(tmp_path):
    """53 processes starting on 2 cores: the launcher's loop is runnable all along but gets a CPU
    only now and then. Its scheduled time (on a CPU or waiting for one) grows with the gap, so no
    node is taken for stopped; a gap it did not spend runnable is a stop."""
    clock, scheduled = Clock(), [50.0]
    watch = PauseWatch(lease_s=3.0, clock=clock, proc=tmp_path, own_time=lambda: scheduled[0])
    pids = {"agent_1": 31, "agent_2": 32}
    for pid in pids.values():
        _set_state(tmp_path, pid, "S")
    watch.poll(pids)
    clock.t += 6.2
    scheduled[0] += 6.1      # waited, runnable, for 6.1 of the 6.2 s
    assert watch.poll(pids) == {} and watch.suspects == {} and abs(watch.starved_s - 6.2) < 1e-9
    clock.t += 6.0
    scheduled[0] += 1.0      # stopped for 5 s of the 6 (SIGSTOP of its process group)
    new = watch.poll(pids)
    assert set(new) == {"agent_1", "agent_2"} and 4.9 < new["agent_1"] < 5.1, new


def test_this_process_s_scheduled_time_grows_with_its_work():
    before = scheduled_s()
    assert before is not None and before > 0
    deadline = time.process_time() + 0.2
    while time.process_time() < deadline:
        pass
    assert scheduled_s() - before >= 0.15
