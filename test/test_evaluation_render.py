"""``gatgs render``: one GIF frame per time step, a final-paths PNG, every input format."""

import json

import numpy as np
import pytest
from PIL import Image

from gatgs_ros.cli.main import EXIT_BAD_INPUT, EXIT_OK, main
from gatgs_ros.config import load_config
from gatgs_ros.presets import generate_cases
from gatgs_ros.core.grid import GridMap
from gatgs_ros.core.movingai import write_map, write_scen
from gatgs_ros.evaluation.episodes import CaseHints, Episode, EpisodeError, load_episode
from gatgs_ros.evaluation.render import write_gif, write_paths_png
from gatgs_ros.evaluation.store import encode_paths

BENCH = load_config("bench")
STYLE = BENCH["render"]


def _episode():
    grid = np.zeros((4, 5), dtype=np.uint8)
    grid[1, 2] = 1
    paths = [[(0, 0), (0, 1), (0, 2), (0, 3), (0, 3), (0, 3)],
             [(3, 4), (3, 3), (3, 2), (3, 2), (2, 2), (2, 1)]]
    return Episode(GridMap(grid), [p[0] for p in paths], [(0, 3), (2, 0)], paths,
                   [set(), {3, 4}], "hand-made")


def _frames(path):
    with Image.open(path) as im:
        assert im.format == "GIF"
        return im.n_frames


def test_gif_has_one_frame_per_step(tmp_path):
    episode = _episode()
    gif = write_gif(episode, tmp_path / "e.gif", STYLE)
    assert _frames(gif) == episode.steps + 1 == 6


def test_png_of_the_final_paths(tmp_path):
    png = write_paths_png(_episode(), tmp_path / "e.png", STYLE)
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size[0] > 100


def test_episode_result_json_finds_its_case_by_name(tmp_path):
    case = generate_cases("20x20_10", 2, 0)[1]
    paths = [[s, s] for s in case.starts]
    record = {"case": case.name, "variant": "gat_gs", "success": False, "paths": paths,
              "modes": [["expert"] + ["learned"] * 9]}
    path = tmp_path / "episode.json"
    path.write_text(json.dumps(record))
    episode = load_episode(path, bench=BENCH)
    assert episode.goals == list(case.goals) and episode.expert[0] == {0}
    assert episode.steps == 1
    with pytest.raises(EpisodeError, match="does not start"):
        load_episode(path, hints=CaseHints(seed=7), bench=BENCH)


def test_eval_lines_with_map_and_scen(tmp_path):
    case = generate_cases("20x20_10", 1, 3)[0]
    write_map(case.gmap, tmp_path / "c.map")
    write_scen(case, tmp_path / "c.scen", "c.map")
    lines = [{"case": "c", "variant": v, "paths": [[s] for s in case.starts],
              "modes": []} for v in ("gat_gs", "gat_g")]
    source = tmp_path / "eval.jsonl"
    source.write_text("".join(json.dumps(r) + "\n" for r in lines))
    hints = CaseHints(map_file=str(tmp_path / "c.map"), scen_file=str(tmp_path / "c.scen"))
    episode = load_episode(source, "c", "gat_g", hints, bench=BENCH)
    assert episode.goals == list(case.goals) and episode.title == "c  gat_g"
    with pytest.raises(EpisodeError, match="2 episodes match"):
        load_episode(source, "c", None, hints, bench=BENCH)
    with pytest.raises(EpisodeError, match="map"):
        load_episode(source, "c", "gat_gs", bench=BENCH)


def test_a_record_carrying_its_map(tmp_path):
    e = _episode()
    record = {"case": "x", "map": ["..@..", ".....", ".....", "....."],
              "goals": e.goals, "trajectories": e.paths,
              "modes": [[0, 0], [0, 1], [0, 1]]}
    path = tmp_path / "result.json"
    path.write_text(json.dumps(record))
    episode = load_episode(path, bench=BENCH)
    assert episode.gmap.grid[0, 2] == 1 and episode.expert == [set(), {1, 2}]


def test_grid_sim_result_names_its_case(tmp_path):
    case = generate_cases("20x20_10", 3, 5)[2]
    guided = [[] for _ in case.starts]
    guided[3] = [0, 4]
    result = {"case": "preset 20x20_10 seed 5 case 2", "map_size": [20, 20],
              "success": False, "trajectories": [[list(s)] for s in case.starts],
              "expert_guided_steps": guided}
    path = tmp_path / "grid_sim.json"
    path.write_text(json.dumps(result, indent=1))
    episode = load_episode(path, bench=BENCH)
    assert episode.goals == list(case.goals)
    assert episode.expert[3] == {0, 4} and not episode.expert[0]
    write_map(case.gmap, tmp_path / "c.map")
    write_scen(case, tmp_path / "c.scen", "c.map")
    result["case"] = f"{tmp_path / 'c.map'} + {tmp_path / 'c.scen'} (all agents)"
    path.write_text(json.dumps(result, indent=1))
    assert load_episode(path, bench=BENCH).goals == list(case.goals)


def test_bench_folder_and_cli(tmp_path, capsys):
    case = generate_cases("20x20_10", 1, 0)[0]
    e = _episode()
    paths = [[s, s, s] for s in case.starts]
    expert = {"preset": "20x20_10", "seed": 0, "index": 0, "case": case.name,
              "expert": {"w": 1.1}, "map": ["".join("@" if v else "." for v in row)
                                            for row in case.gmap.grid],
              "starts": [list(s) for s in case.starts], "goals": [list(g) for g in case.goals],
              "solved": True, "reason": "solved",
              "paths": encode_paths(paths, case.goals, case.gmap.width)}
    episode = dict(expert, method="gat_gs", model="untrained:0",
                   expert_steps=[[1]] + [[]] * 9)
    (tmp_path / "experts.jsonl").write_text(json.dumps(expert) + "\n")
    (tmp_path / "episodes.jsonl").write_text(json.dumps(episode) + "\n")
    (tmp_path / "cases.jsonl").write_text(json.dumps({"preset": "20x20_10", "index": 0}) + "\n")
    got = load_episode(tmp_path / "cases.jsonl", "0", "gat_gs", bench=BENCH)
    assert got.steps == 2 and got.expert[0] == {1} and e.steps == 5
    out = tmp_path / "out"
    assert main(["render", str(tmp_path), "--case", case.name, "--method", "gat_gs",
                 "--out", str(out)]) == EXIT_OK
    assert _frames(out / f"{case.name}_gat_gs.gif") == 3
    assert (out / f"{case.name}_gat_gs.png").is_file()
    assert main(["render", str(tmp_path), "--case", case.name, "--method", "expert",
                 "--out", str(out), "--no-gif"]) == EXIT_OK
    assert (out / f"{case.name}_expert.png").is_file()
    assert main(["render", str(tmp_path), "--case", "9", "--method", "gat_gs",
                 "--out", str(out)]) == EXIT_BAD_INPUT
    assert "not in" in capsys.readouterr().err


def test_a_lifelong_episode_moves_its_goals(tmp_path, capsys):
    """``gatgs eval --lifelong --out`` lines render: each frame shows that step's goals."""
    cases = tmp_path / "cases"
    assert main(["cases", "--preset", "20x20_10", "--count", "1", "--seed", "2",
                 "--out", str(cases)]) == EXIT_OK
    lines = tmp_path / "episodes.jsonl"
    assert main(["eval", "--cases", str(cases), "--variants", "pibt", "--lifelong",
                 "--horizon", "50", "--out", str(lines), "--no-progress"]) == EXIT_OK
    record = json.loads(lines.read_text().splitlines()[0])
    episode = load_episode(lines, hints=CaseHints(cases_dir=str(cases)), bench=BENCH)
    hits = record["reached"][0]
    assert len(hits) >= 2
    (r0, c0, s0), (r1, c1, s1) = hits[:2]
    # robot 0 heads for its first goal up to the step it reaches it, then the second
    assert episode.goals_at(s0)[0] == (r0, c0) and episode.goals_at(s0 + 1)[0] == (r1, c1)
    assert episode.paths[0][s0] == (r0, c0)
    assert episode.goals_at(50) == [tuple(g) for g in record["final_goals"]]
    assert episode.reached_by(50) == sum(len(h) for h in record["reached"])
    assert episode.reached_by(0) == 0
    gif = write_gif(episode, tmp_path / "lifelong.gif", STYLE)
    assert Image.open(gif).n_frames == 51
    capsys.readouterr()
    assert main(["render", str(lines), "--cases-dir", str(cases), "--out",
                 str(tmp_path / "r"), "--no-gif"]) == EXIT_OK
    assert "goals reached (lifelong)" in capsys.readouterr().out
