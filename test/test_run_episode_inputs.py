"""run_episode.sh refuses bad input with one line and exit 2, before it starts anything.

Every probe runs the script with a fresh ``--run-dir``: grid_sim's log there (and the
script's "logs in" line) would mean a process was started.  Paths reach Python as
arguments, never spliced into ``python -c`` source, so a quote in a path is no
SyntaxError and a crafted path runs no code.
"""

import fcntl
import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SCRIPT = REPO / "scripts" / "run_episode.sh"


def _run(*args, cwd=None, env=None):
    return subprocess.run(["bash", str(SCRIPT), *map(str, args)], timeout=60,
                          capture_output=True, text=True, cwd=cwd, env=env)


def _assert_refused(done, run_dir: Path, *words):
    """Assert exit 2, one last stderr line naming the problem, no traceback, no launch."""
    output = done.stdout + done.stderr
    assert done.returncode == 2, output
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("run_episode.sh: "), output
    for word in words:
        assert word in last, output
    assert "Traceback" not in output
    assert "logs in" not in done.stderr, output
    assert not (run_dir / "grid_sim.log").exists() and not (run_dir / "grid_sim.pid").exists()


@pytest.fixture(scope="module")
def case_dir(tmp_path_factory):
    """Return a folder holding one generated 20x20_10 case (case_0000.map/.scen)."""
    from gatgs_ros.cli.main import main

    out = tmp_path_factory.mktemp("case")
    assert main(["cases", "--preset", "20x20_10", "--count", "1", "--out", str(out)]) in (0, None)
    return out


def _copy_case(case_dir: Path, folder: Path):
    folder.mkdir(parents=True)
    for name in ("case_0000.map", "case_0000.scen"):
        shutil.copy(case_dir / name, folder / name)
    return folder / "case_0000.map", folder / "case_0000.scen"


def test_paths_with_a_quote_reach_the_episode(case_dir, tmp_path):
    """Probe 1: a quote in every path is no SyntaxError; the episode runs."""
    quoted = tmp_path / "it's here"
    map_path, scen_path = _copy_case(case_dir, quoted)
    model = REPO / "models" / "gat_gs.pt"
    if model.is_file():
        shutil.copy(model, quoted / "model.pt")
        model = quoted / "model.pt"
    else:
        model = "untrained"
    result = quoted / "out" / "result.json"
    done = _run("--map", map_path, "--scen", scen_path, "--model", model,
                "--time-limit", 1, "--timeout", 60, "--run-dir", quoted / "run",
                "--result", result)
    output = done.stdout + done.stderr
    assert done.returncode in (0, 1), output
    assert "SyntaxError" not in output and "Traceback" not in output
    assert result.is_file(), output


def test_a_crafted_path_runs_no_code(case_dir, tmp_path):
    """Probe 1: a folder name that was valid Python once spliced in is only a name."""
    crafted = tmp_path / "c',print('INJECTED'),'x"
    map_path, scen_path = _copy_case(case_dir, crafted)
    run_dir = tmp_path / "run"
    # The case is read, then the unknown variant stops the run before any launch.
    done = _run("--map", map_path, "--scen", scen_path, "--variant", "no_such_variant",
                "--run-dir", run_dir)
    _assert_refused(done, run_dir, "unknown variant")
    assert "INJECTED" not in (done.stdout + done.stderr).splitlines()


@pytest.mark.parametrize("option, value, words", [
    ("--deadline", "0", ["--deadline", "> 0"]),
    ("--deadline", "-1", ["--deadline"]),
    ("--deadline", "soon", ["--deadline"]),
    ("--time-limit", "-5", ["--time-limit", ">= 0"]),
    ("--time-limit", "1.5", ["--time-limit"]),
    ("--horizon", "-5", ["--horizon", ">= 0"]),
    ("--per-process", "0", ["--per-process", ">= 1"]),
    ("--per-process", "many", ["--per-process"]),
    ("--agents", "1); print('INJECTED')#", ["--agents"]),
    ("--seed", "-1", ["--seed", ">= 0"]),
    ("--seed", "x", ["--seed"]),
    ("--case-index", "1.5", ["--case-index", ">= 0"]),
    ("--timeout", "soon", ["--timeout"]),
    ("--timeout", "-3", ["--timeout", ">= 0"]),
])
def test_bad_numbers_are_refused(tmp_path, option, value, words):
    """Probes 2 and 3: a deadline, time limit, per-process count out of range."""
    run_dir = tmp_path / "run"
    done = _run("--preset", "20x20_10", option, value, "--run-dir", run_dir)
    _assert_refused(done, run_dir, *words)
    assert "INJECTED" not in (done.stdout + done.stderr).splitlines()


@pytest.mark.parametrize("args, words", [
    (["--lifelong"], ["--lifelong needs --horizon"]),
    (["--lifelong", "--horizon", "0"], ["--lifelong needs --horizon"]),
    (["--tasks", "t.json"], ["--tasks needs --lifelong"]),
    (["--task-seed", "3"], ["--task-seed needs --lifelong"]),
    (["--lifelong", "--horizon", "9", "--task-seed", "x"], ["--task-seed", ">= 0"]),
    (["--lifelong", "--horizon", "9", "--tasks", "t.json", "--task-seed", "1"],
     ["exclude each other"]),
    (["--lifelong", "--horizon", "9", "--tasks", "missing.json"], ["task file", "missing"]),
])
def test_bad_lifelong_options_are_refused(tmp_path, args, words):
    """A lifelong run needs its horizon, one task source, and a readable task file."""
    run_dir = tmp_path / "run"
    done = _run("--preset", "20x20_10", *args, "--run-dir", run_dir, cwd=tmp_path)
    _assert_refused(done, run_dir, *words)


def test_an_unwritable_result_is_refused_up_front(tmp_path):
    """Probe 4: --result whose folder cannot be made or written stops the run at once."""
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    run_dir = tmp_path / "run"
    done = _run("--preset", "20x20_10", "--result", a_file / "result.json",
                "--run-dir", run_dir)
    _assert_refused(done, run_dir, "result", str(a_file))
    done = _run("--preset", "20x20_10", "--result", "/proc/result.json", "--run-dir", run_dir)
    _assert_refused(done, run_dir, "result", "/proc")


def test_bad_case_files_are_refused_in_one_line(case_dir, tmp_path):
    """Probe 5: a missing map, or one that is no map, is named in one line."""
    run_dir = tmp_path / "run"
    missing = tmp_path / "missing.map"
    done = _run("--map", missing, "--scen", case_dir / "case_0000.scen", "--run-dir", run_dir)
    _assert_refused(done, run_dir, str(missing))
    not_a_map = case_dir / "case_0000.scen"
    done = _run("--map", not_a_map, "--scen", not_a_map, "--run-dir", run_dir)
    _assert_refused(done, run_dir, str(not_a_map))


def test_an_option_without_its_value_is_refused(tmp_path):
    """Probe: an option given last without its value is one line, not 'unbound variable'."""
    run_dir = tmp_path / "run"
    done = _run("--preset", "20x20_10", "--run-dir", run_dir, "--seed")
    _assert_refused(done, run_dir, "--seed needs a value")


def test_a_bad_fleet_key_file_is_refused(tmp_path):
    """Check --fleet-key names a missing or too short key file before anything starts."""
    run_dir = tmp_path / "run"
    missing = tmp_path / "no_key"
    done = _run("--preset", "20x20_10", "--fleet-key", missing, "--run-dir", run_dir)
    _assert_refused(done, run_dir, "cannot read the fleet key file", str(missing))
    short = tmp_path / "short_key"
    short.write_text("tiny\n")
    done = _run("--preset", "20x20_10", "--fleet-key", short, "--run-dir", run_dir)
    _assert_refused(done, run_dir, "fewer than 16 bytes")


def _hold_locks(lock_dir: Path, ids):
    """Take the domain locks of ``ids`` as another run_episode.sh would; return the files."""
    lock_dir.mkdir(parents=True, exist_ok=True)
    held = []
    for i in ids:
        handle = open(lock_dir / f"domain_{i}.lock", "a+")
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.append(handle)
    return held


def _stub_nodes(folder: Path) -> Path:
    """Write grid_sim and agent stand-ins: grid_sim says its domain in a FATAL line."""
    folder.mkdir()
    (folder / "grid_sim").write_text(
        "#!/bin/sh\necho \"[FATAL] stub grid_sim on domain $ROS_DOMAIN_ID\"\nexit 2\n")
    (folder / "agent").write_text("#!/bin/sh\nexec sleep 30\n")
    for name in ("grid_sim", "agent"):
        (folder / name).chmod(0o755)
    return folder


def _env_without_domain(tmp_path: Path, lock_dir: Path, stubs: Path = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["GATGS_LOCK_DIR"] = str(lock_dir)
    if stubs is not None:
        env["PATH"] = f"{stubs}{os.pathsep}{env['PATH']}"
    return env


def test_the_domain_is_one_no_other_run_holds(tmp_path):
    """Check run_episode.sh takes the one domain id whose lock is free (not $RANDOM).

    Every other id's lock is held here, as 99 runs would hold them; the stand-in
    grid_sim reports the domain it was given (and the script its one FATAL line).
    """
    lock_dir = tmp_path / "locks"
    held = _hold_locks(lock_dir, [i for i in range(1, 101) if i != 37])
    try:
        stubs = _stub_nodes(tmp_path / "bin")
        done = _run("--preset", "20x20_10", "--model", "untrained", "--run-dir",
                    tmp_path / "run", env=_env_without_domain(tmp_path, lock_dir, stubs))
        assert done.returncode == 2, done.stderr
        last = done.stderr.strip().splitlines()[-1]
        assert last == "run_episode.sh: grid_sim stopped: stub grid_sim on domain 37", \
            done.stderr
        assert done.stderr.count("stub grid_sim") == 1
    finally:
        for handle in held:
            handle.close()


def test_no_free_domain_is_one_line(tmp_path):
    """Check that with every domain id taken the script says so and starts nothing."""
    lock_dir = tmp_path / "locks"
    held = _hold_locks(lock_dir, range(1, 101))
    try:
        run_dir = tmp_path / "run"
        done = _run("--preset", "20x20_10", "--run-dir", run_dir,
                    env=_env_without_domain(tmp_path, lock_dir))
        _assert_refused(done, run_dir, "no free ROS domain id", str(lock_dir))
    finally:
        for handle in held:
            handle.close()


def test_python_and_the_script_take_domains_from_the_same_locks(tmp_path):
    """Check take_free_domain (tests, benchmarks) and run_episode.sh never share an id."""
    from gatgs_ros.ros.domains import take_free_domain

    lock_dir = tmp_path / "locks"
    taken = [take_free_domain(lock_dir) for _ in range(99)]
    try:
        ids = {domain for domain, _ in taken}
        assert len(ids) == 99 and ids <= set(range(1, 101))
        (free,) = set(range(1, 101)) - ids
        done = _run("--preset", "20x20_10", "--model", "untrained", "--run-dir",
                    tmp_path / "run",
                    env=_env_without_domain(tmp_path, lock_dir, _stub_nodes(tmp_path / "bin")))
        assert done.stderr.strip().splitlines()[-1] == \
            f"run_episode.sh: grid_sim stopped: stub grid_sim on domain {free}", done.stderr
        freed = taken.pop(0)
        freed[1].close()  # the next callers may take it, and the one the script had
        more = [take_free_domain(lock_dir), take_free_domain(lock_dir)]
        taken += more
        assert {domain for domain, _ in more} == {free, freed[0]}
        with pytest.raises(RuntimeError, match="no free ROS domain id"):
            take_free_domain(lock_dir)
    finally:
        for _, handle in taken:
            handle.close()
