"""Bad input to ``gatgs`` is one error line and exit 2, never a traceback nor accepted.

Subcommands report :class:`~gatgs_ros.cli.main.UsageError` as the whole of stderr
(``gatgs: error: ...``); argparse's own refusals (a type such as
``finite_float``) print its usage block and then one error line.
"""

import shutil

import pytest

from gatgs_ros.cli.main import EXIT_BAD_INPUT, main
from gatgs_ros.policy.checkpoint import save_checkpoint
from gatgs_ros.policy.model import build_net
from gatgs_ros.settings import load_variant

PRESET = "20x20_10"
TRAIN = ["--preset", "quick", "--no-progress", "--threads", "1"]
BENCH = ["--presets", PRESET, "--cases", "1", "--workers", "1", "--no-progress"]


def _usage_error(capsys, argv, needle):
    """Run ``gatgs argv``: exit 2 and stderr is the one line ``gatgs: error: ...needle...``."""
    assert main(argv) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.count("\n") == 1 and err.startswith("gatgs: error: "), err
    assert needle in err, err
    return err


def _argparse_error(capsys, argv, needle):
    """Run ``gatgs argv``: exit 2, argparse's usage block and one error line naming needle."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if "error:" in line]
    assert len(errors) == 1 and needle in errors[0], err
    assert err.splitlines()[-1] == errors[0]
    return errors[0]


@pytest.fixture(scope="module")
def case_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("cases")
    assert main(["cases", "--preset", PRESET, "--count", "1", "--out", str(out)]) == 0
    return ["--map", str(out / "case_0000.map"), "--scen", str(out / "case_0000.scen")]


@pytest.fixture(scope="module")
def run_dir(data_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "gat_gs"
    assert main(["train", "--data", str(data_dir), "--out", str(out), "--epochs", "1",
                 *TRAIN]) == 0
    return out


@pytest.fixture
def regular_file(tmp_path):
    path = tmp_path / "a_file"
    path.write_text("not a folder\n")
    return path


def test_cases_negative_seed(capsys, tmp_path):
    _argparse_error(capsys, ["cases", "--preset", PRESET, "--seed", "-1",
                             "--out", str(tmp_path / "c")], "--seed: must be >= 0")
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("flag, value", [("--w", "nan"), ("--w", "inf"),
                                         ("--time-limit", "nan"), ("--time-limit", "inf")])
def test_solve_non_finite_numbers(capsys, case_files, flag, value):
    line = _argparse_error(capsys, ["solve", *case_files, flag, value],
                           f"argument {flag}: must be a finite number")
    assert value in line


@pytest.mark.parametrize("value", ["-1", "0"])
def test_solve_time_limit_not_positive(capsys, case_files, value):
    _usage_error(capsys, ["solve", *case_files, "--time-limit", value],
                 "--time-limit must be positive")


def test_dataset_out_is_a_file(capsys, regular_file):
    _usage_error(capsys, ["dataset", "--out", str(regular_file), "--preset", "quick",
                          "--no-progress"], f"--out: {regular_file} exists and is not a folder")
    _usage_error(capsys, ["dataset", "--out", str(regular_file / "sub"), "--preset", "quick",
                          "--no-progress"], f"--out: {regular_file} exists and is not a folder")


def test_dataset_negative_seed(capsys, tmp_path):
    _argparse_error(capsys, ["dataset", "--out", str(tmp_path / "d"), "--preset", "quick",
                             "--seed", "-1", "--no-progress"], "--seed: must be >= 0")
    assert not (tmp_path / "d").exists()


def test_bench_out_is_a_file(capsys, regular_file):
    _usage_error(capsys, ["bench", "--out", str(regular_file), "--untrained", *BENCH],
                 f"--out: {regular_file} exists and is not a folder")


@pytest.mark.parametrize("flag, value, needle", [
    ("--time-limit-factor", "nan", "time-limit factor must be a positive number, got nan"),
    ("--time-limit-factor", "inf", "time-limit factor must be a positive number, got inf"),
    ("--seed", "-1", "case seed must be >= 0, got -1"),
])
def test_bench_bad_numbers(capsys, tmp_path, flag, value, needle):
    _usage_error(capsys, ["bench", "--out", str(tmp_path / "b"), "--untrained", *BENCH,
                          flag, value], needle)
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("kind, needle", [
    ("corrupt", "cannot read checkpoint"),
    ("other variant", "(trained as gnn) does not fit variant gat_gs"),
])
def test_bench_refuses_unusable_checkpoints_before_running(capsys, tmp_path, kind, needle):
    models = tmp_path / "models"
    models.mkdir()
    path = models / f"{load_variant('gat_gs').weights}.pt"
    if kind == "corrupt":
        path.write_bytes(b"definitely not a torch file\n")
    else:
        save_checkpoint(path, build_net(load_variant("gnn").architecture(), 0), "gnn")
    out = tmp_path / "b"
    err = _usage_error(capsys, ["bench", "--out", str(out), "--models", str(models),
                                "--methods", "gat_gs", *BENCH], needle)
    assert str(path) in err and "method gat_gs" in err
    assert not out.exists()


@pytest.mark.parametrize("flag", ["--lr", "--time-budget-min", "--skip-loss-weight",
                                  "--selection-loss-weight"])
def test_train_non_finite_numbers(capsys, tmp_path, flag):
    _argparse_error(capsys, ["train", "--data", str(tmp_path), "--out", str(tmp_path / "r"),
                             flag, "nan", *TRAIN], f"argument {flag}: must be a finite number")


@pytest.mark.parametrize("flag", ["--skip-loss-weight", "--selection-loss-weight"])
def test_train_negative_loss_weights(capsys, data_dir, tmp_path, flag):
    out = tmp_path / "r"
    _usage_error(capsys, ["train", "--data", str(data_dir), "--out", str(out), flag, "-1",
                          *TRAIN], f"{flag} must be >= 0, got -1.0")
    assert not out.exists()


def test_train_out_is_a_file(capsys, data_dir, regular_file):
    _usage_error(capsys, ["train", "--data", str(data_dir), "--out", str(regular_file),
                          *TRAIN], f"--out: {regular_file} exists and is not a folder")


@pytest.mark.parametrize("made", [False, True])
def test_train_resume_with_nothing_to_resume(capsys, data_dir, tmp_path, made):
    out = tmp_path / "r"
    if made:
        out.mkdir()
    _usage_error(capsys, ["train", "--data", str(data_dir), "--out", str(out), "--resume",
                          *TRAIN], f"nothing to resume in {out}")
    assert out.exists() == made and (not made or not any(out.iterdir()))


@pytest.mark.parametrize("name, needle", [
    ("state.pt", "cannot resume from {path}: corrupt"),
    ("additions.npz", "cannot resume from {path}: corrupt"),
    ("run.json", "{path} is unreadable"),
])
def test_train_resume_from_a_corrupt_file(capsys, data_dir, run_dir, tmp_path, name, needle):
    out = tmp_path / "r"
    shutil.copytree(run_dir, out)
    path = out / name
    path.write_bytes(b"\x00corrupt\n")
    _usage_error(capsys, ["train", "--data", str(data_dir), "--out", str(out), "--resume",
                          "--epochs", "2", *TRAIN], needle.format(path=path))


@pytest.mark.parametrize("flag, value, needle", [
    ("--temperature", "0", "temperature must be a finite number > 0"),
    ("--distance-weight", "-1", "distance_weight must be a finite number >= 0"),
])
def test_eval_bad_preference_rule(capsys, tmp_path, flag, value, needle):
    """A bad temperature or distance weight is refused before any model loads."""
    assert main(["cases", "--preset", PRESET, "--count", "1", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    _usage_error(capsys, ["eval", "--cases", str(tmp_path), "--untrained", flag, value],
                 needle)


def test_eval_non_finite_temperature(capsys, tmp_path):
    """--temperature nan is argparse's refusal."""
    _argparse_error(capsys, ["eval", "--cases", str(tmp_path), "--temperature", "nan"],
                    "must be a finite number")
