"""The kambara CLI: --help everywhere, clear errors on bad arguments, evaluate and
sweep end to end on tiny grids, results directories never overwritten."""

import pytest
import yaml

from agents.cli import main


def _fails(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("cmd", [[], ["train"], ["evaluate"], ["sweep"], ["compare"]])
def test_help(cmd, capsys):
    with pytest.raises(SystemExit) as exc:
        main(cmd + ["--help"])
    assert exc.value.code == 0
    assert "usage: kambara" in capsys.readouterr().out


def test_unknown_controller(capsys):
    err = _fails(["evaluate", "--controller", "pid", "mpc", "--seeds", "1"], capsys)
    assert "unknown controller 'mpc'" in err and "'lqg'" in err and "ppo:RUN_DIR" in err


def test_missing_run_dir(capsys, tmp_path):
    err = _fails(["evaluate", "--controller", f"ppo:{tmp_path}/nope"], capsys)
    assert "does not exist" in err


def test_observation_not_in_set(capsys):
    err = _fails(["evaluate", "--observation", "truth", "oracle"], capsys)
    assert "invalid choice: 'oracle'" in err and "'filtered'" in err


def test_unknown_env_and_factor(capsys):
    err = _fails(["evaluate", "--env", "Kambara-Moon-v0"], capsys)
    assert "unknown env id 'Kambara-Moon-v0'" in err and "Kambara-Waypoint-v0" in err
    err = _fails(["sweep", "--factor", "gravity", "--seeds", "1"], capsys)
    assert "unknown sweep factor 'gravity'" in err and "dropout" in err


def test_train_missing_config_key(capsys, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"Kambara-DepthHeading-v0": {"algo": "ppo",
                                                                "policy": "MlpPolicy"}}))
    err = _fails(["train", "--config", str(path)], capsys)
    assert str(path) in err and "missing required key 'n_timesteps'" in err


def test_bad_controller_config(capsys, tmp_path):
    path = tmp_path / "gains.yaml"
    path.write_text(yaml.safe_dump({"pid": {"depth": "fast"}}))
    err = _fails(["evaluate", "--controller-config", str(path), "--seeds", "1"], capsys)
    assert str(path) in err and "pid key 'depth' = 'fast'" in err


def test_nonpositive_seeds(capsys):
    assert "--seeds = 0" in _fails(["evaluate", "--seeds", "0"], capsys)


def test_evaluate_end_to_end_never_overwrites(tmp_path, capsys):
    out = tmp_path / "ev"
    argv = ["evaluate", "--controller", "pid", "zero", "--observation", "truth", "filtered",
            "--seeds", "2", "--workers", "1", "--out", str(out), "--no-plots"]
    assert main(argv) == 0
    text = (out / "summary.md").read_text()
    assert "| DepthHeading | thesis | pid | truth | kf | 2 |" in text
    assert "Price of estimation" in text
    assert main(argv) == 0
    assert (tmp_path / "ev-2" / "summary.md").is_file()
    assert (out / "summary.md").read_text() == text
    capsys.readouterr()


def test_sweep_end_to_end(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", "--factor", "dropout", "--levels", "0", "0.4", "--controller",
                 "lqg", "--seeds", "2", "--workers", "1", "--out", str(out)]) == 0
    files = {p.name for p in out.iterdir()}
    assert {"sweep.csv", "summary.md", "price.csv", "curves_dropout.png"} <= files
    rows = (out / "sweep.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2 * 2          # levels x observations x seeds
    capsys.readouterr()


def test_classical_controller_rejects_raw_sensor_observation(capsys, tmp_path):
    err = _fails(["evaluate", "--controller", "pid", "--observation", "sensors", "--seeds", "1",
                  "--workers", "1", "--out", str(tmp_path / "x")], capsys)
    assert "observation 'sensors'" in err and "'filtered'" in err
