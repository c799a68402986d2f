"""Start a fleet from Python: grid_sim and agent processes, their logs, the result, cleanup.

The one fleet launcher: the test suite, the runtime benchmark and
``scripts/run_episode.sh`` (through :mod:`gatgs_ros.ros.episode_runner`) all
start fleets with it.  Each process runs in its own session (inside a network
namespace when given a ``prefix`` such as ``ip netns exec NS``), its output goes
line by line to a log file and to memory (:meth:`Proc.wait_for` waits for a
line), and :meth:`FleetLauncher.close` (also on leaving a ``with`` block) stops
every process it started: SIGTERM to every group, then SIGKILL to what is left.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from .params import ros_args

PACKAGE = "gatgs_ros"


def executables_dir() -> Path:
    """Return ``<prefix>/lib/gatgs_ros``, where ``ros2 run`` finds the nodes.

    The first prefix of this Python (a venv made the ROS prefix) and of
    ``AMENT_PREFIX_PATH`` that has them.
    """
    prefixes = [sys.prefix, *filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(":"))]
    for prefix in prefixes:
        folder = Path(prefix) / "lib" / PACKAGE
        if (folder / "agent").is_file():
            return folder
    raise FileNotFoundError(f"no {PACKAGE} executables under {', '.join(prefixes)}: "
                            "install the package (tools/bootstrap.sh)")


class Proc:
    """One started process: its output is collected line by line in a thread."""

    def __init__(self, name: str, argv: Sequence[str], log: Path,
                 env: Optional[Dict[str, str]] = None, remember: bool = True):
        self.name = name
        self.log = log
        self.remember = remember  # keep the output in memory (False: in the log only)
        self.lines: List[str] = []
        self._cond = threading.Condition()
        self.popen = subprocess.Popen(
            [str(a) for a in argv], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, env=dict(env or os.environ), start_new_session=True)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        with open(self.log, "w") as out:
            for line in self.popen.stdout:
                out.write(line)
                out.flush()
                if self.remember:
                    with self._cond:
                        self.lines.append(line)
                        self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_for(self, pattern: str, timeout: float = 240.0) -> Optional[re.Match]:
        """Block until an output line matches ``pattern`` (or the process ends)."""
        regex = re.compile(pattern)
        end = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    found = regex.search(line)
                    if found:
                        return found
                seen = len(self.lines)
                if self.popen.poll() is not None and not self._thread.is_alive():
                    return None
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.5))

    def output(self) -> str:
        """Everything printed so far."""
        with self._cond:
            return "".join(self.lines)

    def kill(self, sig=signal.SIGKILL) -> None:
        """Send ``sig`` to the process group."""
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, grace: float = 10.0) -> None:
        """SIGTERM the group, then SIGKILL what is left; reap."""
        stop_all([self], grace)
        self._thread.join(5)


def stop_all(procs: Sequence[Proc], grace: float = 10.0) -> None:
    """SIGTERM every group, wait up to ``grace`` s for them all, SIGKILL what is left."""
    for proc in procs:
        if proc.popen.poll() is None:
            proc.kill(signal.SIGTERM)
    end = time.monotonic() + grace
    for proc in procs:
        try:
            proc.popen.wait(max(0.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for proc in procs:
        proc.kill(signal.SIGKILL)  # the group: a child the node left behind too
        proc.popen.wait()


class FleetLauncher:
    """grid_sim plus agent processes on one case (a context manager that cleans up).

    ``sim_params`` and ``agent_params`` are the nodes' parameters (the case's are
    given to both); ``sim_args``/``agent_args`` more ``--ros-args`` words as a user
    typed them (after the parameters: they win); ``env`` is every process's
    environment (default: this process's), ``agent_env`` the agents' if they need
    another; ``bin_dir`` holds the ``grid_sim`` and ``agent`` executables (default:
    :func:`executables_dir`); ``result_file`` is grid_sim's (default
    ``FOLDER/result.json``); ``remember=False`` keeps output in the logs only.
    """

    def __init__(self, folder: Path, case_args: Dict[str, object],
                 sim_params: Dict[str, object] = None, agent_params: Dict[str, object] = None,
                 agent_env: Optional[Dict[str, str]] = None, bin_dir: Optional[Path] = None,
                 env: Optional[Dict[str, str]] = None, sim_args: Sequence[str] = (),
                 agent_args: Sequence[str] = (), result_file: Optional[Path] = None,
                 remember: bool = True):
        self.bin_dir = Path(bin_dir) if bin_dir is not None else executables_dir()
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.case_args = dict(case_args)
        self.sim_params = dict(sim_params or {})
        self.agent_params = dict(agent_params or {})
        self.env = env
        self.agent_env = agent_env if agent_env is not None else env
        self.sim_args, self.agent_args = list(sim_args), list(agent_args)
        self.result_file = Path(result_file) if result_file else self.folder / "result.json"
        self.remember = remember
        self.sim: Optional[Proc] = None
        self.agents: Dict[str, Proc] = {}

    def start_sim(self, prefix: Sequence[str] = (), **extra) -> Proc:
        """Start grid_sim on the case (``prefix``: a command it runs under)."""
        params = {**self.case_args, "result_file": self.result_file, **self.sim_params,
                  **extra}
        self.sim = Proc("grid_sim", [*prefix, self.bin_dir / "grid_sim", *ros_args(params),
                                     *self.sim_args],
                        self.folder / "grid_sim.log", self.env, self.remember)
        return self.sim

    def start_agents(self, robot_ids: Sequence[int], tag: str = None,
                     prefix: Sequence[str] = (), log_dir: Optional[Path] = None,
                     **extra) -> Proc:
        """Start one agent process hosting ``robot_ids`` (its log in ``log_dir``)."""
        tag = tag or "agents_" + "_".join(str(i) for i in robot_ids)
        params = {**self.case_args, **self.agent_params, "robot_ids": list(robot_ids),
                  **extra}
        proc = Proc(tag, [*prefix, self.bin_dir / "agent", *ros_args(params),
                          *self.agent_args],
                    Path(log_dir or self.folder) / f"{tag}.log", self.agent_env, self.remember)
        self.agents[tag] = proc
        return proc

    def wait_sim(self, timeout: Optional[float] = None) -> int:
        """Wait for grid_sim's exit code (``timeout``: a hang guard, ``TimeoutError``)."""
        try:
            return self.sim.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            raise TimeoutError(f"grid_sim did not finish within {timeout} s:\n"
                               + self.sim.output()[-3000:]) from None

    def result(self) -> dict:
        """Return the result JSON grid_sim wrote."""
        return json.loads(self.result_file.read_text())

    def logs(self) -> str:
        """Return the tail of every process's output, for failure messages."""
        parts = []
        for proc in [self.sim, *self.agents.values()]:
            if proc is not None:
                code = proc.popen.poll()
                state = "running" if code is None else f"exited {code}"
                parts.append(f"--- {proc.name} ({state}) ---\n{proc.output()[-2000:]}")
        return "\n".join(parts)

    def run(self, robots: int, per_process: int, timeout: Optional[float] = None) -> int:
        """Start grid_sim and ``robots`` agents, ``per_process`` a process; return its exit."""
        self.start_sim()
        for k in range(0, robots, per_process):
            self.start_agents(range(k, min(robots, k + per_process)))
        return self.wait_sim(timeout)

    def pids(self) -> List[int]:
        """Return the pids of every process started (each leads its own process group)."""
        return [p.popen.pid for p in [self.sim, *self.agents.values()] if p is not None]

    def close(self) -> None:
        """Stop every process this fleet started."""
        stop_all([p for p in [*self.agents.values(), self.sim] if p is not None])

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
