"""The kambara CLI: --help everywhere, clear errors on bad arguments, evaluate and
sweep end to end on tiny grids, results directories never overwritten."""

from pathlib import Path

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


@pytest.mark.parametrize("argv, message", [
    (["evaluate", "--estimator-config", "{q: [1"],
     r"--estimator-config '\{q: \[1': not valid YAML"),
    (["record", "--env-kwargs", "{sensors: [", "--seeds", "1"], r"--env-kwargs .*not valid YAML"),
])
def test_malformed_yaml_options_name_the_option(argv, message, capsys, tmp_path,
                                                 monkeypatch):
    import re

    monkeypatch.chdir(tmp_path)  # nothing may be written, and nowhere near the checkout
    assert re.search(message, _fails(argv, capsys))


def test_a_long_inline_yaml_option_is_read_as_yaml_not_as_a_path():
    from agents.cli import _estimator_config

    text = "{q_linear: 1.0e-3, note: " + "x" * 300 + "}"  # longer than a file name may be
    assert _estimator_config(text) == {"q_linear": 1e-3, "note": "x" * 300}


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


class _Killed(Exception):
    """Stands in for the process dying half-way through writing its results."""


def _die(*args, **kwargs):
    raise _Killed


def _only_partial(parent, name):
    """The run left nothing named ``name`` (or ``name-2``...), only a partial folder."""
    names = sorted(p.name for p in parent.iterdir())
    assert not [n for n in names if n == name or n.startswith(f"{name}-")], names
    (partial,) = [parent / n for n in names if n.startswith(f"{name}.partial-")]
    return partial


def test_evaluate_killed_while_writing_leaves_only_a_partial_folder(tmp_path, monkeypatch,
                                                                   capsys):
    monkeypatch.setattr("agents.report.plot_traces", _die)      # after the CSVs and bars
    with pytest.raises(_Killed):
        main(["evaluate", "--controller", "zero", "--observation", "truth", "--seeds", "1",
              "--workers", "1", "--out", str(tmp_path / "ev")])
    partial = _only_partial(tmp_path, "ev")
    assert (partial / "episodes.csv").is_file()
    capsys.readouterr()


def test_sweep_killed_while_writing_leaves_only_a_partial_folder(tmp_path, monkeypatch,
                                                                capsys):
    monkeypatch.setattr("agents.sweep.plot_curves", _die)
    with pytest.raises(_Killed):
        main(["sweep", "--factor", "dropout", "--levels", "0", "--controller", "zero",
              "--seeds", "1", "--workers", "1", "--out", str(tmp_path / "sw")])
    assert (_only_partial(tmp_path, "sw") / "sweep.csv").is_file()
    capsys.readouterr()


def test_compare_trains_inside_its_partial_folder(tmp_path, monkeypatch, capsys):
    roots = []

    def train_one(args):
        roots.append(args[2])
        raise _Killed

    monkeypatch.setattr("agents.compare._train_one", train_one)
    with pytest.raises(_Killed):
        main(["compare", "--quick", "--workers", "1", "--out", str(tmp_path / "cmp")])
    partial = _only_partial(tmp_path, "cmp")
    assert roots == [str(partial / "runs")]
    capsys.readouterr()


def test_publish_never_replaces_an_existing_run(tmp_path):
    from kambara_env._io import partial_dir, publish_dir

    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "keep.txt").write_text("old")
    (tmp_path / "out-2").mkdir()                   # even an empty folder is not replaced
    partial = partial_dir(tmp_path / "out")
    assert partial.name.startswith("out.partial-")
    (partial / "new.txt").write_text("new")
    final = publish_dir(partial, tmp_path / "out")
    assert final == tmp_path / "out-3" and (final / "new.txt").read_text() == "new"
    assert (tmp_path / "out" / "keep.txt").read_text() == "old"
    assert list((tmp_path / "out-2").iterdir()) == [] and not partial.exists()


def test_publish_creates_a_missing_parent(tmp_path):
    # a resumed partial folder published to an `out` in a folder that does not exist yet
    from kambara_env._io import partial_dir, publish_dir

    partial = partial_dir(tmp_path / "elsewhere" / "grid")
    (partial / "r.txt").write_text("r")
    final = publish_dir(partial, tmp_path / "results" / "memory")
    assert final == tmp_path / "results" / "memory" and (final / "r.txt").read_text() == "r"


def test_benchmark_resume_publishes_beside_the_partial_folder(tmp_path):
    from agents.benchmark import DEFAULT_OUT, out_folder

    partial = tmp_path / "grid5" / "priority.partial-12851"
    assert out_folder(None, partial) == tmp_path / "grid5" / "priority"
    assert out_folder("x/y", partial) == Path("x/y")
    assert out_folder(None, None) == Path(DEFAULT_OUT)


def _train_config(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump({"Kambara-DepthHeading-v0": {
        "algo": "ppo", "n_timesteps": 64, "policy": "MlpPolicy", "n_steps": 32,
        "batch_size": 32, "n_epochs": 1, "policy_kwargs": {"net_arch": [8]}}}))
    return path


@pytest.mark.parametrize("where", ["make_vec_env", "new_run_dir"])
def test_ctrl_c_during_train_start_up_marks_the_run_interrupted(tmp_path, monkeypatch, capsys,
                                                                where):
    import json
    import os
    import signal

    import agents.train

    original = getattr(agents.train, where)

    def interrupted(*args, **kwargs):             # a real SIGINT at this point of start-up
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(10**5):                    # the handler runs between bytecodes
            pass
        if where == "make_vec_env":
            raise AssertionError("SIGINT was not delivered")
        return original(*args, **kwargs)          # Ctrl-C is held while the run is created

    monkeypatch.setattr(f"agents.train.{where}", interrupted)
    try:
        code = main(["train", "--config", str(_train_config(tmp_path)), "--runs-dir",
                     str(tmp_path / "runs"), "--no-progress"])
    except KeyboardInterrupt:
        pytest.fail("KeyboardInterrupt escaped: the user sees a traceback")
    assert code == 0
    (run,) = list((tmp_path / "runs").iterdir())
    meta = json.loads((run / "run.json").read_text())
    assert meta["status"] == "interrupted" and meta["timesteps"] == 0
    assert not (run / "model.zip").exists()
    assert "during start-up" in capsys.readouterr().err


@pytest.mark.parametrize("module", ["stable_baselines3", "torch"])
def test_train_without_the_rl_extra_names_the_extra(tmp_path, monkeypatch, capsys, module):
    import sys

    monkeypatch.setitem(sys.modules, module, None)     # `import module` now fails
    err = _fails(["train", "--config", str(_train_config(tmp_path)), "--runs-dir",
                  str(tmp_path / "runs")], capsys)
    assert 'pip install -e ".[rl]"' in err and module in err
    assert "Traceback" not in err
    assert not (tmp_path / "runs").exists()


def _no_jobs(*args, **kwargs):
    raise AssertionError("jobs ran before the arguments were validated")


def test_sweep_metric_is_validated_before_any_job(monkeypatch, capsys, tmp_path):
    from agents.sweep import sweep

    monkeypatch.setattr("agents.sweep.run_jobs", _no_jobs)
    err = _fails(["sweep", "--factor", "dropout", "--metric", "foo", "--seeds", "1",
                  "--out", str(tmp_path / "sw")], capsys)
    assert "'foo'" in err and "pos_rmse_m" in err and "heading_rmse_deg" in err
    with pytest.raises(ValueError, match="--metric 'foo'; expected one of"):
        sweep(["dropout"], ["pid"], metric="foo", out=tmp_path / "sw")
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "est_heading_rmse_deg, nees, nis" in help_text


def _parsers():
    from agents.cli import _parser

    top = _parser()
    (sub,) = [a for a in top._actions if a.__class__.__name__ == "_SubParsersAction"]
    return [("kambara", top)] + [(f"kambara {n}", p) for n, p in sub.choices.items()]


def test_every_option_has_help_text():
    missing = [f"{name} {'/'.join(a.option_strings) or a.dest}"
               for name, parser in _parsers() for a in parser._actions
               if a.help is None or not str(a.help).strip()]
    assert not missing, f"options without help: {missing}"
