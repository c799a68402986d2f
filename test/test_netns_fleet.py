"""Robots on separate hosts: scripts/netns_fleet.sh over network namespaces and a bridge.

Every "host" is a network namespace the script makes and deletes itself; traffic
crosses a veth pair and a bridge, never leaves those namespaces.  The tests need
root and ``ip netns`` and skip with the reason otherwise (the ``netns`` fixture
probes that once, when the first of them runs, not when the file is collected).
Deadlines and timeouts in the equivalence run are generous hang guards; nothing
asserts on timing.
"""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros_support import (  # noqa: E402
    HANG_GUARD_S, REPO, alive, assert_same_as_in_process, in_process, kill_leftovers,
    model_for_tests, pids_of_run, same_paths,
)

SCRIPT = REPO / "scripts" / "netns_fleet.sh"
CASE = ["--preset", "20x20_10", "--seed", "0", "--case-index", "2"]
TIME_LIMIT = 40
HOSTS = 4  # grid_sim on host 0, the 10 robots over hosts 1..3


def _netns_unavailable():
    if os.geteuid() != 0:
        return "needs root (network namespaces): run the tests as root"
    name = f"gatgs-probe-{os.getpid()}"
    try:
        probe = subprocess.run(["ip", "netns", "add", name], capture_output=True, timeout=30)
        subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"ip netns is unavailable ({err})"
    if probe.returncode != 0:
        return f"cannot create network namespaces: {probe.stderr.decode().strip()}"
    return None


@pytest.fixture(scope="module")
def netns():
    """Skip, with the reason, unless network namespaces can be made here."""
    reason = _netns_unavailable()
    if reason is not None:
        pytest.skip(reason)


needs_netns = pytest.mark.usefixtures("netns")


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("netns_fleet")


@pytest.fixture(scope="module")
def case():
    from gatgs_ros.presets import generate_cases

    return generate_cases("20x20_10", 3, 0)[2]


def _run(args, timeout=HANG_GUARD_S + 60, until=None):
    """Run a script to its end (or, with ``until(proc)``, SIGINT it once that holds)."""
    proc = subprocess.Popen(["bash", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        if until is not None:
            end = time.monotonic() + HANG_GUARD_S
            while time.monotonic() < end and proc.poll() is None and not until():
                time.sleep(0.2)
            proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, out


def _namespaces_of(out: str):
    """The script's namespace prefix (from its first line) and what of it is left."""
    tag = re.search(r"on a bridge in (gatgs\d+)-sw", out)
    assert tag, out
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    # "gatgs12-" and not "gatgs12": a parallel run's gatgs123-h0 is not ours.
    return [line.split()[0] for line in listed.splitlines()
            if line.startswith(tag.group(1) + "-")]


def _no_leftovers(run_dir: Path, out: str):
    pids = pids_of_run(run_dir)
    try:
        assert not [p for p in pids if alive(p)], "processes left behind\n" + out
        assert not _namespaces_of(out), "network namespaces left behind"
    finally:
        kill_leftovers(pids)


@needs_netns
@pytest.mark.timeout(400)
def test_three_hosts_equal_one_host_and_in_process(case, workdir, tmp_path):
    """Check 10 robots over 3 hosts (multicast discovery) match loopback and in-process."""
    model = model_for_tests(workdir)
    common = [*CASE, "--model", model, "--per-process", "2", "--time-limit", TIME_LIMIT,
              "--deadline", "60", "--agent-param", "feature_timeout_s:=30.0",
              "--timeout", int(HANG_GUARD_S)]
    multi_dir, single_dir = tmp_path / "hosts", tmp_path / "loopback"
    code, out = _run([SCRIPT, "--hosts", HOSTS, "--discovery", "multicast",
                      "--run-dir", multi_dir, *common])
    _no_leftovers(multi_dir, out)
    for h, robots in ((1, "0-2"), (2, "3-5"), (3, "6-9")):
        assert re.search(rf"robots {robots} in gatgs\d+-h{h}", out), out
    single_code, single_out = _run([REPO / "scripts" / "run_episode.sh",
                                    "--run-dir", single_dir, *common])
    print(out, single_out, sep="\n")  # shown by pytest when an assertion fails
    multi = json.loads((multi_dir / "result.json").read_text())
    single = json.loads((single_dir / "result.json").read_text())
    expected = in_process(case, model, "gat_gs", TIME_LIMIT)
    assert_same_as_in_process(multi, expected, code)
    assert_same_as_in_process(single, expected, single_code)
    assert same_paths(multi["paths"]) == same_paths(single["paths"])
    for key in ("transfers_per_agent", "comm_frequency", "expert_steps_per_agent"):
        assert multi[key] == single[key]
    assert expected.comm_frequency > 0


@needs_netns
@pytest.mark.timeout(400)
def test_a_cut_host_is_lost_counted_and_rejoins(workdir, tmp_path):
    """Check a host cut off mid-episode: its robots are lost, requests time out, all rejoin."""
    model = model_for_tests(workdir, "gat_g")  # GAT-G asks every robot it sees
    run_dir = tmp_path / "cut"
    # The deadline leaves the robots that keep their link room for a timed-out request
    # on a loaded machine; the cut outlasts the deadline, so host 3 is lost for a while.
    code, out = _run([SCRIPT, "--hosts", HOSTS, "--discovery", "static", "--cut", "3:5:6",
                      "--run-dir", run_dir, *CASE, "--variant", "gat_g", "--model", model,
                      "--time-limit", 60, "--step-period", "0.1", "--deadline", "3",
                      "--agent-param", "feature_timeout_s:=1.0",
                      "--timeout", int(HANG_GUARD_S)])
    _no_leftovers(run_dir, out)
    assert "host 3 cut after step 5" in out and "host 3 restored" in out, out
    result = json.loads((run_dir / "result.json").read_text())
    assert code == 1 and result["steps"] == 60, out  # the simulator went on to the limit
    lost = {r["robot"]: r for r in result["lost_robots"]}
    assert sorted(lost) == [6, 7, 8, 9], out  # exactly the robots of host 3
    for record in lost.values():
        assert record["first_missed_step"] >= 5 and record["absent_steps"] >= 1
        first, last = record["absent_spans"][0]
        assert record["rejoined"] and record["rejoined"][0]["step"] == last + 1
        assert not record["lost_at_end"]
    assert result["requests"]["timed_out"] > 0, out
    # Most failures are timeouts; a peer rejoining may also refuse a request for a step
    # it has not reached, which fails without timing out.
    assert result["requests"]["timed_out"] <= result["requests"]["failed"]
    assert result["cross_check"]["consistent"], result["cross_check"]
    # Stale actions the cut robots sent for steps that had passed are rejected, counted.
    assert set(result["rejected"]["by_reason"]) >= {"stale_step"}


@needs_netns
@pytest.mark.timeout(300)
def test_interrupt_tears_the_namespaces_down(workdir, tmp_path):
    """Check Ctrl-C stops every process and deletes every namespace the script made."""
    model = model_for_tests(workdir)
    run_dir = tmp_path / "interrupted"
    log = run_dir / "grid_sim.log"
    code, out = _run([SCRIPT, "--hosts", 2, "--run-dir", run_dir, *CASE, "--model", model,
                      "--time-limit", 1000, "--step-period", "0.2",
                      "--sim-param", "log_progress_every:=1"],
                     until=lambda: log.is_file() and "step 2:" in log.read_text())
    assert code == 130, out
    _no_leftovers(run_dir, out)


@needs_netns
@pytest.mark.timeout(200)
def test_packet_loss_drops_datagrams_inside_the_namespaces_only(tmp_path):
    """``--loss P``: nftables in each host's namespace drops UDP on its link; the episode
    still ends with a result, and the drops are counted per host and direction."""
    if shutil.which("nft") is None:
        pytest.skip("nftables is not installed (tools/bootstrap.sh installs it as root)")
    run_dir = tmp_path / "lossy"
    code, out = _run([SCRIPT, "--hosts", 3, "--loss", 5, *CASE, "--time-limit", 2,
                      "--deadline", 1, "--agent-param", "feature_timeout_s:=0.3",
                      "--run-dir", run_dir, "--timeout", int(HANG_GUARD_S)])
    _no_leftovers(run_dir, out)
    assert code in (0, 1), out
    assert "5% UDP loss on every host link" in out
    result = json.loads((run_dir / "result.json").read_text())
    assert result["steps"] == 2
    counts = re.findall(r"host (\d): dropped_in=(\d+) dropped_out=(\d+)",
                        (run_dir / "loss.log").read_text())
    assert [h for h, _, _ in counts] == ["0", "1", "2"], out
    assert sum(int(i) + int(o) for _, i, o in counts) > 0
    # nothing outside the namespaces was touched: no such table on this host
    here = subprocess.run(["nft", "list", "tables"], capture_output=True, text=True).stdout
    assert "gatgs_loss" not in here


def test_a_bad_loss_is_refused():
    done = subprocess.run(["bash", str(SCRIPT), "--loss", "150", *CASE], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1].startswith("netns_fleet.sh: ")
    # as root the value is checked; without root the script says it needs root first
    want = "--loss must be a whole per cent" if os.geteuid() == 0 else "needs root"
    assert want in done.stderr.strip().splitlines()[-1]
