"""``gatgs bench``: run every method on the seeded cases of every preset, resumably, in parallel.

Why this shape:

* **Rows: a method under a shield.**  Each learned method runs under every
  shield of ``shields`` (``config/bench.yaml``): ``idle``, the paper's, keeps the
  variant's name (``gat_gs``: the paper-reproduction rows), ``pibt`` (CS-PIBT,
  :mod:`gatgs_ros.core.arbiter`) is the row ``gat_gs+pibt``; with ``pibt`` the
  non-learned baseline row ``pibt`` is added, so every table shows what the
  learned policy adds over it.
* **Same cases, same expert, for everyone.**  Case ``i`` of a preset is
  ``generate_cases(preset, N, seed)[i]`` (a prefix of any larger run).  ECBS
  (:func:`gatgs_ros.core.ecbs.solve_ecbs`) solves each case once; the result,
  with the case itself, goes to ``experts.jsonl`` and every method and every
  rerun reuses it.  A case the expert does not solve is reported and left out
  of every method alike.
* **The policy's own simulator.**  Each method runs
  :func:`gatgs_ros.policy.simulator.simulate` with the expert's makespan and
  flowtime, so the time limit (``time_limit_factor`` x makespan) and ``f_v``
  follow the simulator's rule; the factor comes from ``config/bench.yaml``.
* **Resumable.**  One line per finished ``(preset, method, case)`` in
  ``cases.jsonl`` (metrics) and ``episodes.jsonl`` (trajectories), appended and
  flushed at once; a rerun skips the lines it finds for the same seed, model and
  time-limit factor, so stopping and restarting loses at most the cases in flight.
* **Deterministic in parallel.**  Each task depends only on its case, its
  weights and the config (the policy's arithmetic is exact), never on which
  worker ran it or in what order; results are written in case order.  Workers
  use one torch thread each.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

from gatgs_ros.config import share_dir
from gatgs_ros.core import metrics
from gatgs_ros.core.arbiter import IDLE, PIBT
from gatgs_ros.core.episode_settings import SimSettings
from gatgs_ros.presets import CATEGORY_1, CATEGORY_2, GROUPS, PRESETS, generate_cases

from . import figures, report
from .aggregation import Summary, aggregate, exclusions, paired_flowtime, summarize_lifelong
from .bench_experts import (
    cache_key, case_from_record, expert_case_record, fingerprint, solve_expert, unsolved_record)
from .bench_models import BenchError, ModelSpec, model_specs, row_settings
from .rows import BASELINE, ROW_SHIELDS, row_label
from .store import JsonlWriter, encode_paths, expert_steps, latest_by, read_jsonl

# One thread per worker for every math library, so the cores go to parallel cases.
BLAS_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
# The sections of config/bench.yaml a run may take its defaults from (--dense, --lifelong).
SECTIONS = ("dense", "lifelong")


def resolve_presets(names: Iterable[str]) -> List[str]:
    """Expand ``category_1`` / ``category_2`` and check every name; keep order, drop repeats."""
    out: List[str] = []
    for name in names:
        for preset in GROUPS.get(name, (name,)):
            if preset not in PRESETS:
                known = ", ".join(list(GROUPS) + list(PRESETS))
                raise BenchError(f"unknown preset {preset!r} (known: {known})")
            if preset not in out:
                out.append(preset)
    return out


def resolve_shields(names: Iterable[str]) -> List[str]:
    """Check the row shield names (keys of ``ROW_SHIELDS``); keep order, drop repeats."""
    out: List[str] = []
    for name in names:
        if name not in ROW_SHIELDS:
            raise BenchError(f"unknown shield {name!r} (known: {', '.join(ROW_SHIELDS)})")
        if name not in out:
            out.append(name)
    if not out:
        raise BenchError("no shield to run")
    return out


def resolve_methods(names: Iterable[str], expert: str) -> List[str]:
    """Check the method names against ``config/policy.yaml``; the expert row is implied."""
    from gatgs_ros.settings import variant_names  # noqa: PLC0415

    known = variant_names()
    out: List[str] = []
    for name in names:
        if name == expert:
            continue
        if name not in known:
            raise BenchError(f"unknown method {name!r} (known: {', '.join(known)})")
        if name not in out:
            out.append(name)
    return out


# -- models ------------------------------------------------------------------------


# -- the learned methods -----------------------------------------------------------

_POLICIES: dict = {}


def init_worker() -> None:
    """Worker setup: one torch thread, so the cores go to parallel cases."""
    import torch  # noqa: PLC0415

    torch.set_num_threads(1)


def _policy(spec: ModelSpec):
    from gatgs_ros.policy.api import Policy  # noqa: PLC0415

    if spec.variant is None:
        return None  # the baseline: simulate's non-learned PIBT
    key = (spec.variant, spec.path, spec.untrained_seed)
    if key not in _POLICIES:
        if spec.path is None:
            _POLICIES[key] = Policy.untrained(spec.variant, seed=spec.untrained_seed)
        else:
            _POLICIES[key] = Policy.load(spec.path, spec.variant)
    return _POLICIES[key]


def run_episode(task: Tuple[ModelSpec, dict, SimSettings, Optional[int], Optional[int]]
                ) -> Tuple[dict, dict]:
    """Roll one method out on one cached case; return its ``(cases, episodes)`` records.

    With a task seed the episode is lifelong (the seeded task stream, ``horizon``
    steps); its record adds the goals reached and the throughput.
    """
    from gatgs_ros.core.reference import ExpertReference  # noqa: PLC0415
    from gatgs_ros.core.tasks import task_stream  # noqa: PLC0415

    from .rollouts import roll_out, roll_out_lifelong  # noqa: PLC0415 (imports torch)

    spec, expert, settings, horizon, task_seed = task
    factor = settings.time_limit.factor
    case = case_from_record(expert)
    policies = {spec.method: _policy(spec)}
    if task_seed is None:
        ref = ExpertReference(expert["makespan"], expert["flowtime"], expert["reason"])
        (rollout,) = roll_out(case, policies, settings, expert=ref, horizon=horizon)
    else:
        tasks = task_stream(case.gmap, case.starts, case.goals, task_seed)
        (rollout,) = roll_out_lifelong(case, policies, settings, tasks, horizon)
    res, cpu = rollout.result, rollout.cpu_time
    guided = expert_steps(res.modes, case.num_agents)
    arrived = metrics.arrival_steps(res.paths, case.goals)
    key = {"preset": expert["preset"], "seed": expert["seed"], "index": expert["index"],
           "case": case.name, "method": spec.method, "model": spec.model_id,
           "time_limit_factor": factor, "horizon": horizon, "task_seed": task_seed}
    record = dict(key, agents=case.num_agents, success=bool(res.success), steps=res.steps,
                  time_limit=res.time_limit, makespan=res.makespan, flowtime=res.flowtime,
                  expert_makespan=res.expert_makespan, expert_flowtime=res.expert_flowtime,
                  flowtime_variation=res.flowtime_variation,
                  soc_lower_bound=res.soc_lower_bound, soc_ratio=res.soc_ratio,
                  comm_frequency=res.comm_frequency,
                  expert_guided_steps=sum(len(g) for g in guided),
                  arrived=sum(a is not None for a in arrived), wall_time=res.wall_time,
                  cpu_time=cpu)
    if task_seed is not None:
        record.update(goals=sum(len(r) for r in res.reached), throughput=res.throughput,
                      reached=res.reached)
    episode = dict(key, width=case.gmap.width, steps=res.steps,
                   paths=encode_paths(res.paths, case.goals, case.gmap.width),
                   expert_steps=guided,
                   transfers=[int(sum(t)) for t in res.transfers])
    return record, episode


# -- the run -----------------------------------------------------------------------


@dataclass
class BenchSpec:
    """What one ``gatgs bench`` run does; :meth:`from_config` fills the defaults."""

    out: Path
    presets: List[str]
    methods: List[str]
    cases: int
    seed: int
    workers: int
    time_limit_factor: float
    untrained: bool = False
    models_dir: Optional[Path] = None
    expert_time_limit_s: Optional[float] = None
    progress: bool = True
    shields: List[str] = field(default_factory=lambda: [IDLE])
    horizon: Optional[int] = None
    solve_expert: bool = True
    task_seed: Optional[int] = None
    config: Mapping = field(kw_only=True, repr=False)
    sim: SimSettings = field(kw_only=True, repr=False)

    @classmethod
    def from_config(cls, out, config: Mapping, sim: SimSettings, section: Optional[str] = None,
                    **overrides) -> "BenchSpec":
        """Take the defaults of ``config`` (``config/bench.yaml``) or of its section.

        ``section`` is ``dense`` or ``lifelong``; episodes run with ``sim`` under
        each row's shield; ``None`` overrides are ignored.
        """
        cfg = config
        if section is not None and section not in SECTIONS:
            raise BenchError(f"unknown bench section {section!r} (known: "
                             f"{', '.join(SECTIONS)})")
        name = section
        section = cfg[name] if name else cfg
        given = {k: v for k, v in overrides.items() if v is not None}
        spec = cls(out=Path(out),
                   presets=resolve_presets(given.pop("presets", section["presets"])),
                   methods=resolve_methods(given.pop("methods", section["methods"]),
                                           cfg["expert_method"]),
                   cases=int(given.pop("cases", section["cases"])),
                   seed=int(given.pop("seed", section["seed"])),
                   workers=int(given.pop("workers", cfg["workers"])),
                   time_limit_factor=float(given.pop("time_limit_factor",
                                                     cfg["time_limit_factor"])),
                   expert_time_limit_s=cfg["expert_time_limit_s"],
                   progress=bool(cfg["progress"]),
                   shields=resolve_shields(given.pop("shields", section["shields"])),
                   horizon=given.pop("horizon", section["horizon"]),
                   solve_expert=bool(given.pop("solve_expert", section["expert"])),
                   task_seed=given.pop("task_seed", section.get("task_seed")),
                   config=cfg, sim=sim)
        for key, value in given.items():
            if not hasattr(spec, key):
                raise TypeError(f"unknown bench setting {key!r}")
            setattr(spec, key, value)
        if spec.cases <= 0:
            raise BenchError(f"the case count must be positive, got {spec.cases}")
        if spec.seed < 0:
            raise BenchError(f"the case seed must be >= 0, got {spec.seed}")
        if not (math.isfinite(spec.time_limit_factor) and spec.time_limit_factor > 0):
            raise BenchError(f"the time-limit factor must be a positive number, got "
                             f"{spec.time_limit_factor}")
        if spec.workers < 0:
            raise BenchError(f"workers must be >= 0 (0: every core), got {spec.workers}")
        if spec.horizon is not None and spec.horizon <= 0:
            raise BenchError(f"the horizon must be a positive number of steps, got "
                             f"{spec.horizon}")
        if spec.task_seed is not None and spec.task_seed < 0:
            raise BenchError(f"the task seed must be >= 0, got {spec.task_seed}")
        if spec.lifelong and (spec.horizon is None or spec.solve_expert):
            raise BenchError("a lifelong run needs a horizon and no expert")
        return spec

    @property
    def lifelong(self) -> bool:
        """Tell whether the episodes run with tasks that keep coming: a task seed is set."""
        return self.task_seed is not None

    @property
    def expert(self) -> str:
        """The name of the expert's reference row."""
        return self.config["expert_method"]

    def file(self, name: str) -> Path:
        """Return the path of output ``name`` (a key of ``files:`` in ``config/bench.yaml``)."""
        return self.out / self.config["files"][name]


@dataclass
class BenchResult:
    """What a run produced: the aggregate rows, the counts of work done, the files."""

    summaries: List[Summary]
    ran: int
    skipped: int
    excluded: Dict[str, List[Tuple[str, str]]]
    wall_s: float
    files: List[Path]


class _Runner:
    """Map tasks in order: in-process for one worker, else over a spawn pool made on first use."""

    def __init__(self, workers: int):
        self.workers = workers or os.cpu_count() or 1
        self.pool = None
        self._ready = False

    def map(self, fn, tasks):
        if not tasks:
            return iter(())
        if not self._ready:
            if self.workers > 1:
                ctx = multiprocessing.get_context("spawn")
                # The BLAS pools start with the workers' numpy import, before any
                # initializer runs: only the inherited environment reaches them.
                saved = {k: os.environ.get(k) for k in BLAS_THREAD_VARS}
                os.environ.update({k: "1" for k in BLAS_THREAD_VARS})
                try:
                    self.pool = ctx.Pool(self.workers, initializer=init_worker)
                finally:
                    for key, value in saved.items():
                        if value is None:
                            os.environ.pop(key, None)
                        else:
                            os.environ[key] = value
            else:
                init_worker()
            self._ready = True
        if self.pool is None:
            return map(fn, tasks)
        return self.pool.imap(fn, tasks)

    def close(self):
        if self.pool is not None:
            self.pool.close()
            self.pool.join()

    def terminate(self):
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()


def _bar(spec: BenchSpec, total: int, done: int, desc: str):
    from tqdm import tqdm  # noqa: PLC0415

    return tqdm(total=total, initial=done, desc=desc, unit="case", leave=True,
                disable=not spec.progress, dynamic_ncols=True)


def _expert_phase(spec, runner, preset, limits, cached, writer) -> List[dict]:
    """Return the expert records of cases ``0..N-1`` of ``preset``, solving uncached ones."""
    key = cache_key(limits)

    def usable(i):
        rec = cached.get((preset, spec.seed, i))
        return rec if rec is not None and rec.get("expert") == key else None

    have = {i: usable(i) for i in range(spec.cases)}
    todo = [i for i, rec in have.items() if rec is None]
    solve = solve_expert if spec.solve_expert else unsolved_record
    if todo:
        cases = generate_cases(preset, spec.cases, spec.seed)
        for i in range(spec.cases):  # a cache from an older case generator is stale
            if have[i] is not None and have[i]["fingerprint"] != fingerprint(cases[i]):
                have[i] = None
                todo.append(i)
        todo.sort()
        tasks = [(preset, spec.seed, i, cases[i], limits) for i in todo]
        with _bar(spec, spec.cases, spec.cases - len(todo), f"{preset} expert") as bar:
            for record in runner.map(solve, tasks):
                writer.write(record)
                have[record["index"]] = record
                bar.update()
    return [have[i] for i in range(spec.cases)]


def run_bench(spec: BenchSpec) -> BenchResult:
    """Run (or resume) the bench of ``spec`` and write every output; see the module doc."""
    began = time.perf_counter()
    models = model_specs(spec.methods, spec.sim, spec.models_dir, spec.untrained,
                         int(spec.config["untrained_seed"]), spec.shields)
    spec.out.mkdir(parents=True, exist_ok=True)
    limits = spec.sim.expert.within(spec.expert_time_limit_s) if spec.solve_expert else None
    expert_id = f"ecbs:w={cache_key(limits).get('w')}"
    done_key = _done_key
    cached = latest_by(read_jsonl(spec.file("experts")),
                       lambda r: (r["preset"], r["seed"], r["index"]))
    finished = latest_by(read_jsonl(spec.file("cases")), done_key)
    ran = skipped = 0
    runner = _Runner(spec.workers)
    try:
        with JsonlWriter(spec.file("experts")) as experts_out, \
                JsonlWriter(spec.file("cases")) as cases_out, \
                JsonlWriter(spec.file("episodes")) as episodes_out:
            for preset in spec.presets:
                experts = _expert_phase(spec, runner, preset, limits, cached, experts_out)
                solved = [e for e in experts if e["solved"] or not spec.solve_expert]
                for e in solved:
                    if not e["solved"]:
                        continue
                    row = expert_case_record(e, expert_id, spec.expert)
                    if done_key(row) not in finished:
                        cases_out.write(row)
                        finished[done_key(row)] = row
                for method, model in models.items():
                    keys = {e["index"]: (preset, spec.seed, e["index"], method,
                                         model.model_id, spec.time_limit_factor, spec.horizon,
                                         spec.task_seed)
                            for e in solved}
                    todo = [e for e in solved if keys[e["index"]] not in finished]
                    skipped += len(solved) - len(todo)
                    label = row_label(method, spec.config)
                    settings = row_settings(spec.sim, model.shield).with_time_limit_factor(
                        spec.time_limit_factor)
                    tasks = [(model, e, settings, spec.horizon, spec.task_seed) for e in todo]
                    with _bar(spec, len(solved), len(solved) - len(todo),
                              f"{preset} {label}") as bar:
                        for record, episode in runner.map(run_episode, tasks):
                            episodes_out.write(episode)
                            cases_out.write(record)
                            finished[done_key(record)] = record
                            ran += 1
                            bar.update()
        runner.close()
    except BaseException:
        runner.terminate()
        raise
    wall = time.perf_counter() - began
    return _finish(spec, models, expert_id, ran, skipped, wall)


def _done_key(record: dict) -> tuple:
    return (record["preset"], record["seed"], record["index"], record["method"],
            record["model"], record["time_limit_factor"], record.get("horizon"),
            record.get("task_seed"))


def selected_records(spec: BenchSpec, models: Dict[str, ModelSpec], expert_id: str
                     ) -> Tuple[List[dict], List[dict]]:
    """Return the ``cases.jsonl`` and ``experts.jsonl`` records of ``spec``'s run."""
    experts = latest_by(read_jsonl(spec.file("experts")),
                        lambda r: (r["preset"], r["seed"], r["index"]))
    experts = [experts[(p, spec.seed, i)] for p in spec.presets for i in range(spec.cases)
               if (p, spec.seed, i) in experts]
    wanted = {(e["preset"], e["index"]) for e in experts
              if e["solved"] or not spec.solve_expert}
    ids = {m: (s.model_id, spec.time_limit_factor, spec.horizon, spec.task_seed)
           for m, s in models.items()}
    ids[spec.expert] = (expert_id, None, None, None)
    records = [r for r in latest_by(read_jsonl(spec.file("cases")), _done_key).values()
               if r["seed"] == spec.seed and (r["preset"], r["index"]) in wanted
               and ids.get(r["method"]) == (r["model"], r["time_limit_factor"],
                                            r.get("horizon"), r.get("task_seed"))]
    records.sort(key=lambda r: (r["preset"], r["method"], r["index"]))
    return records, experts


def _finish(spec, models, expert_id, ran, skipped, wall) -> BenchResult:
    records, experts = selected_records(spec, models, expert_id)
    if spec.lifelong:
        return _finish_lifelong(spec, models, expert_id, experts, records, ran, skipped, wall)
    methods = [spec.expert] + list(models)
    summaries = aggregate(records, float(spec.config["confidence"]), spec.presets, methods)
    excluded = exclusions(experts) if spec.solve_expert else {}
    paired = []
    if BASELINE in models:
        paired = paired_flowtime(records, BASELINE,
                                 [m for m, s in models.items()
                                  if s.shield == PIBT and s.variant is not None],
                                 spec.presets)
    manifest = _manifest(spec, models, expert_id, experts, ran, wall)
    files = report.write_outputs(spec.out, summaries, excluded, manifest, spec.config, paired)
    if any(p in CATEGORY_1 or p in CATEGORY_2 for p in spec.presets):  # Fig. 7's presets
        files += figures.write_figures(spec.out, summaries, spec.config)
    spec.file("manifest").write_text(json.dumps(manifest, indent=2) + "\n")
    return BenchResult(summaries, ran, skipped, excluded, wall,
                       [spec.file("manifest")] + files)


def _finish_lifelong(spec, models, expert_id, experts, records, ran, skipped, wall
                     ) -> BenchResult:
    """Write the outputs of a lifelong run: throughput per preset and method, its figure."""
    confidence = float(spec.config["confidence"])
    rows = lifelong_rows(records, spec.presets, list(models), confidence)
    manifest = _manifest(spec, models, expert_id, experts, ran, wall)
    files = report.write_lifelong(spec.out, rows, manifest, spec.config)
    files += figures.write_throughput(spec.out, rows, spec.config)
    spec.file("manifest").write_text(json.dumps(manifest, indent=2) + "\n")
    return BenchResult([], ran, skipped, {}, wall, [spec.file("manifest")] + files)


def lifelong_rows(records: Sequence[dict], presets: Sequence[str], methods: Sequence[str],
                  confidence: float) -> List[dict]:
    """One row per ``(preset, method)``: robots and :func:`summarize_lifelong`'s fields."""
    rows = []
    for preset in presets:
        for method in methods:
            mine = [r for r in records if r["preset"] == preset and r["method"] == method]
            if mine:
                summary = summarize_lifelong(method, mine, confidence).as_dict()
                rows.append(dict(preset=preset, agents=mine[0]["agents"], **summary))
    return rows


def _shown_path(path: Optional[str]) -> Optional[str]:
    """Name a model file as the outputs show it: the package's own as ``models/<file>``.

    The default models folder is the installed share folder, whose absolute path
    says only where this machine keeps its venv; the sha256 beside it names the bytes.
    """
    if path is None:
        return None
    try:
        return str(Path(path).resolve().relative_to(share_dir().resolve()))
    except ValueError:
        return path


def _manifest(spec, models, expert_id, experts, ran, wall) -> dict:
    previous = {}
    if spec.file("manifest").is_file():
        try:
            previous = json.loads(spec.file("manifest").read_text())
        except json.JSONDecodeError:
            previous = {}
    runs = list(previous.get("runs", [])) + [{
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S"), "wall_s": round(wall, 3),
        "episodes_run": ran, "workers": spec.workers or os.cpu_count(),
        "cpu_count": os.cpu_count()}]
    return {"presets": spec.presets, "methods": spec.methods, "shields": spec.shields,
            "rows": list(models), "expert": spec.expert,
            "expert_model": expert_id, "cases": spec.cases, "seed": spec.seed,
            "time_limit_factor": spec.time_limit_factor, "horizon": spec.horizon,
            "solve_expert": spec.solve_expert, "task_seed": spec.task_seed,
            "untrained": spec.untrained,
            "models": {m: {"file": _shown_path(s.path), "id": s.model_id, "shield": s.shield}
                       for m, s in models.items()},
            "expert_cases": len(experts),
            "expert_solved": sum(bool(e["solved"]) for e in experts),
            "runs": runs}
