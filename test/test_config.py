"""One checked, read-only config per YAML file: unknown keys and wrong types are one line."""

import copy
import json
import pickle
import shutil

import pytest
import yaml

from gatgs_ros.config import (
    ConfigError, FrozenDict, FrozenList, config_dir, deep_update, load_config,
    load_node_config, load_preset)
from gatgs_ros.settings import load_variant

SOURCE = config_dir()
NAMES = sorted(p.stem for p in SOURCE.glob("*.yaml"))


def _one_line_naming(err, file, key):
    text = str(err.value)
    assert "\n" not in text and f"{file}.yaml" in text and key in text, text


@pytest.mark.parametrize("name", NAMES)
def test_every_file_loads_read_only_and_equal_to_its_yaml(name):
    """Check each file loads (checked against itself), equals its YAML and refuses changes."""
    cfg = load_config(name)
    raw = yaml.safe_load((config_dir() / f"{name}.yaml").read_text())
    if len(raw) == 1 and "ros__parameters" in next(iter(raw.values())):
        raw = next(iter(raw.values()))["ros__parameters"]
    assert isinstance(cfg, FrozenDict) and cfg == raw
    assert json.loads(json.dumps(cfg)) == raw
    with pytest.raises(TypeError, match="read-only"):
        cfg["new_key"] = 1
    key = next(iter(cfg))
    with pytest.raises(TypeError, match="read-only"):
        del cfg[key]
    plain = copy.deepcopy(cfg)
    plain["new_key"] = 1
    assert type(plain) is dict and "new_key" not in cfg
    again = pickle.loads(pickle.dumps(cfg))
    assert again == cfg and isinstance(again, FrozenDict) and again.spec == cfg.spec


def test_a_misspelled_override_is_one_line_naming_file_and_key():
    """Check the issue's example (``detla``) and deeper typos are refused, with a hint."""
    with pytest.raises(ConfigError) as err:
        load_config("policy", {"switching": {"detla": 2}})
    _one_line_naming(err, "policy", "switching.detla")
    assert "did you mean 'delta'" in str(err.value)
    with pytest.raises(ConfigError) as err:
        load_variant("gat_gs", {"switching": {"detla": 2}})
    _one_line_naming(err, "policy", "switching.detla")
    with pytest.raises(ConfigError) as err:
        load_variant("gat_gs", {"variants": {"gat_gs": {"model": {"cnn": {"chanels": [1]}}}}})
    _one_line_naming(err, "policy", "variants.gat_gs.model.cnn.chanels")
    with pytest.raises(ConfigError) as err:
        load_variant("gat_gs", {"variants": {"gat_gs": {"switching": {"rout": "fov_detour"}}}})
    _one_line_naming(err, "policy", "variants.gat_gs.switching.rout")
    with pytest.raises(ConfigError) as err:
        deep_update(load_config("sim"), {"shielding": {"sheild": "idle"}})
    _one_line_naming(err, "sim", "shielding.sheild")
    with pytest.raises(ConfigError) as err:
        load_node_config("grid_sim", {"step_deadline": 1.0})
    _one_line_naming(err, "grid_sim", "step_deadline")
    with pytest.raises(ConfigError) as err:
        load_preset("training", "train", "quick", {"epoch": 3})
    _one_line_naming(err, "training", "train.epoch")


@pytest.mark.parametrize("name, override, key", [
    ("policy", {"switching": {"delta": "2"}}, "switching.delta"),
    ("policy", {"switching": {"delta": 2.5}}, "switching.delta"),
    ("policy", {"switching": 2}, "switching"),
    ("policy", {"model": {"cnn": {"channels": [32, "x", 64]}}}, "model.cnn.channels.1"),
    ("policy", {"model": {"observation": {"fov": 7}}}, "model.observation.fov"),
    ("policy", {"variants": {"gat_gs": {"strategy_switch": "yes"}}},
     "variants.gat_gs.strategy_switch"),
    ("sim", {"validate": 1}, "validate"),
    ("sim", {"shielding": {"temperature": "hot"}}, "shielding.temperature"),
    ("sim", {"time_limit_factor": None}, "time_limit_factor"),
    ("cases", {"presets": {"9x9_1": {"height": "9"}}}, "presets.9x9_1.height"),
    ("agent", {"qos_depth": "10"}, "qos_depth"),
])
def test_a_wrong_type_is_one_line_naming_file_and_key(name, override, key):
    """Check a value of another type than the default's is refused."""
    with pytest.raises(ConfigError) as err:
        load_config(name, override)
    _one_line_naming(err, name, key)


def test_good_overrides_merge_and_stay_read_only():
    """Check numbers widen to float keys, nulls take their type, named entries can be added."""
    sim = deep_update(load_config("sim"), {"time_limit_factor": 2, "expert_time_limit_s": 5})
    assert sim["time_limit_factor"] == 2 and sim["expert_time_limit_s"] == 5
    assert sim["shielding"] == load_config("sim")["shielding"]
    assert isinstance(sim, FrozenDict) and isinstance(sim["shielding"], FrozenDict)
    policy = load_config("policy", {"variants": {"mine": {"comm_range": 2.5,
                                                          "model": {"mlp": {"hidden": [8]}}}},
                                    "model": {"observation": {"fov": (9, 9)}}})
    assert policy["variants"]["mine"] == {"comm_range": 2.5, "model": {"mlp": {"hidden": [8]}}}
    assert isinstance(policy["model"]["observation"]["fov"], FrozenList)
    with pytest.raises(TypeError, match="read-only"):
        policy["model"]["observation"]["fov"].append(3)
    cases = deep_update(load_config("cases"), {"presets": {"9x9_1": {
        "height": 9, "width": 9, "num_agents": 1, "density": 0.2}}})
    assert cases["presets"]["9x9_1"]["density"] == 0.2
    quick = load_preset("training", "dataset", "quick", {"workers": 2, "seed": None})
    assert quick["workers"] == 2 and quick["preset"] == "quick"
    assert quick["seed"] == load_config("training")["dataset"]["seed"]
    assert load_config("training")["dataset"]["workers"] is None
    # plain dicts merge as before, unchecked
    assert deep_update({"a": {"b": 1}}, {"a": {"c": 2}}) == {"a": {"b": 1, "c": 2}}


def _config_copy(tmp_path, monkeypatch, name, edit):
    doc = yaml.safe_load((SOURCE / f"{name}.yaml").read_text())
    edit(doc)
    folder = tmp_path / "config"
    folder.mkdir(exist_ok=True)
    for path in SOURCE.glob("*.yaml"):
        shutil.copy(path, folder / path.name)
    (folder / f"{name}.yaml").write_text(yaml.safe_dump(doc))
    monkeypatch.setenv("GATGS_CONFIG_DIR", str(folder))


@pytest.mark.parametrize("name, edit, key", [
    ("cases", lambda d: d["presets"]["20x20_10"].update(height="20"), "presets.20x20_10.height"),
    ("cases", lambda d: d["presets"]["20x20_10"].update(densty=0.2), "presets.20x20_10.densty"),
    ("training", lambda d: d["train"]["presets"]["quick"].update(epoch=3),
     "train.presets.quick.epoch"),
    ("training", lambda d: d["dataset"]["presets"]["quick"].update(maps="six"),
     "dataset.presets.quick.maps"),
    ("policy", lambda d: d["variants"]["gnn"].update(comm_range="3"), "variants.gnn.comm_range"),
    ("policy", lambda d: d["model"]["cnn"].update(channels=[32, 32.5, 64]),
     "model.cnn.channels.1"),
    ("sim", lambda d: d.update(validate=None), "validate"),
    ("bench", lambda d: d.update(expert_time_limit_s="soon"), "expert_time_limit_s"),
])
def test_a_bad_file_is_one_line_naming_file_and_key(tmp_path, monkeypatch, name, edit, key):
    """Check a wrong type or a stray key in a config file itself is refused at load."""
    _config_copy(tmp_path, monkeypatch, name, edit)
    with pytest.raises(ConfigError) as err:
        load_config(name)
    _one_line_naming(err, name, key)


def test_a_changed_file_is_read_again(tmp_path, monkeypatch):
    """Check the loader's cache follows the file on disk."""
    _config_copy(tmp_path, monkeypatch, "expert", lambda d: d["ecbs"].update(w=1.5))
    assert load_config("expert")["ecbs"]["w"] == 1.5
    _config_copy(tmp_path, monkeypatch, "expert", lambda d: d["ecbs"].update(w=1.25))
    assert load_config("expert")["ecbs"]["w"] == 1.25


def test_the_nodes_defaults_are_the_simulators():
    """grid_sim's shield and the agents' preference rule default to config/sim.yaml's."""
    sim = load_config("sim")["shielding"]
    agent, grid_sim = load_node_config("agent"), load_node_config("grid_sim")
    assert grid_sim["shield"] == sim["shield"] and grid_sim["arbitration"] == sim["arbitration"]
    assert [agent[k] for k in ("preferences", "temperature", "preference_seed",
                               "distance_weight")] == \
        [sim[k] for k in ("preferences", "temperature", "seed", "distance_weight")]
