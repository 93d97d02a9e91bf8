"""Every script in benchmarks/, examples/ and baselines/ runs at its smallest settings.

Each test runs one script in this process (its ``main(argv)``, or the example file as
``__main__``), in a scratch directory, and checks what it printed: a benchmark's table has
positive, finite figures and its scipy reference agrees with the environment; a baseline saves a
network that loads and reports its episode; an example reports what it flew. Together they take
well under a minute.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib.util
import io
import json
import math
import re
import runpy
import shutil
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import spacegc_envs

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
ENV_IDS = spacegc_envs.env_ids()


def load_script(path: Path):
    """The script as a module, with tests/test_baselines.py's loader (by path: pytest's
    importlib import mode puts no test directory on sys.path)."""
    spec = importlib.util.spec_from_file_location(
        "_test_baselines_loader", TESTS / "test_baselines.py"
    )
    helpers = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(helpers)  # skips the caller when torch or SB3 is missing
    return helpers.load_baseline(path)


def load_benchmark(name: str):
    path = ROOT / "benchmarks" / name
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def table_rows(text: str) -> dict[str, list[str]]:
    """The markdown table rows of ``text`` whose first cell is an environment id."""
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] in ENV_IDS:
            rows[cells[0]] = cells
    return rows


def positive_finite(cell: str) -> bool:
    value = float(cell)
    return math.isfinite(value) and value > 0


# ------------------------------------------------------------------------------------ benchmarks
def test_step_speed_table_and_careful_scipy_agreement(capsys):
    load_benchmark("step_speed.py").main(["--steps", "30", "--scipy-steps", "3"])
    rows = table_rows(capsys.readouterr().out)
    assert sorted(rows) == sorted(ENV_IDS)
    for env_id, cells in rows.items():
        ours, careful, careful_diff, numpy_us, numpy_diff = (
            cells[1],
            cells[3],
            cells[5],
            cells[6],
            cells[8],
        )
        assert positive_finite(ours) and positive_finite(careful) and positive_finite(numpy_us)
        # Both scipy references integrate the same system as the environment.
        assert float(careful_diff) < 1e-8 and float(numpy_diff) < 1e-8, (env_id, cells)
        assert float(cells[4]) == pytest.approx(float(careful) / float(ours), rel=0.06)


def test_step_speed_without_scipy(capsys):
    load_benchmark("step_speed.py").main(
        ["--steps", "20", "--scipy-steps", "0", "--envs", "SpaceGC/GTOC11-v0"]
    )
    (cells,) = table_rows(capsys.readouterr().out).values()
    assert positive_finite(cells[1]) and cells[3:] == ["-"] * 6


def test_careful_scipy_rhs_is_the_numpy_rhs():
    """The scalar right-hand side is the numpy one (rotating frame, mass flow) at random states."""
    import gymnasium as gym

    step_speed = load_benchmark("step_speed.py")
    rng = np.random.default_rng(1)
    for env_id in ENV_IDS:
        env = gym.make(env_id).unwrapped
        reference = step_speed.ScipyStep(env)
        n = env.constants.dimension
        for _ in range(3):
            y = rng.normal(size=n) + np.r_[2.0, 0, 0, 0, 0, 0, 1.0][:n]
            throttle, direction = rng.uniform(), rng.normal(size=3)
            careful = reference.careful_rhs(throttle, direction)(0.0, y)
            np.testing.assert_allclose(
                careful, reference.numpy_rhs(0.0, y, throttle, direction), rtol=1e-14, atol=1e-15
            )


def test_tolerance_protocol_compares_the_protocol_episodes(capsys):
    bench = load_benchmark("tolerance_protocol.py")
    bench.main(["--envs", "gtoc11", "--tolerances", "1e-4", "--samples", "2", "--split", "dev"])
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| 1e-04 |")]
    assert [row.split(" | ")[3] for row in rows] == ["ZOH", "OD", "EX"], out
    # GTOC11's long rendezvous amplifies a 1e-4 tolerance: episodes differ, and the table says so
    cells = [row.strip("| ").split(" | ") for row in rows]
    assert all(int(c[4]) == 2 and 0 <= int(c[7]) <= 2 for c in cells), out
    assert any(float(c[8]) > 0 for c in cells), out
    with pytest.raises(SystemExit):
        bench.main(["--envs", "gtoc11", "--tolerances", "2"])


def test_surface_screening_compares_the_protocol_landings(capsys):
    bench = load_benchmark("surface_screening.py")
    arguments = ["--envs", "67p", "--samples", "2", "--split", "dev", "--repeats", "1"]
    bench.main([*arguments, "--policy", "ppo", "--lanes", "2", "--vector-steps", "3"])
    out = capsys.readouterr().out
    assert "policy ppo" in out, out
    assert "make_vec(2), zero-order hold, ppo network: screened" in out, out
    rows = [line.strip("| ").split(" | ") for line in out.splitlines() if line.startswith("| ")]
    rows = [r for r in rows if r[0] in ("ZOH", "OD", "EX")]
    assert [r[0] for r in rows] == ["ZOH", "OD", "EX"], out
    # Same outcomes and verdicts; differences, where any, at rounding.
    assert all(r[1] == "2" and r[2] == "0" and r[3] == "0" for r in rows), out
    assert all(float(r[6]) < 1e-6 for r in rows), out
    assert "screened:" in out and "unscreened:" in out


def test_integrated_speed_table(capsys):
    load_benchmark("integrated_speed.py").main(
        [
            "--steps",
            "5",
            "--vector-steps",
            "5",
            "--num-envs",
            "2",
            "--scipy-steps",
            "3",
            "--envs",
            "SpaceGC/EarthMars-v0",
        ]
    )
    (cells,) = table_rows(capsys.readouterr().out).values()
    # Builds, us/step (one env, eps, batched, batched eps, scipy, scipy x2) and ratios.
    assert all(positive_finite(c) for c in cells[2:14]), cells
    assert float(cells[14]) < 1e-9  # the default tolerance against machine epsilon
    assert float(cells[15]) < 1e-8 and float(cells[16]) < 1e-8  # scipy agrees


def test_vector_speed_table(capsys):
    load_benchmark("vector_speed.py").main(
        ["--steps", "5", "--num-envs", "2", "--envs", "SpaceGC/GTOC11-v0", "SpaceGC/67P-v0"]
    )
    rows = table_rows(capsys.readouterr().out)
    assert sorted(rows) == ["SpaceGC/67P-v0", "SpaceGC/GTOC11-v0"]
    assert all(positive_finite(c) for cells in rows.values() for c in cells[1:4])


def test_training_step_cost_rows(capsys):
    load_benchmark("training_step_cost.py").main(
        ["--envs", "SpaceGC/GTOC11-v0", "--repeats", "1", "--steps", "16", "--scipy-steps", "20"]
    )
    rows = [line for line in capsys.readouterr().out.splitlines() if "| SpaceGC/" in line]
    assert len(rows) == 4
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert float(cells[2].split()[0]) > 0 and float(cells[3]) > 0
        assert float(cells[5]) < 1e-8  # scipy's final states agree with the environment's


def test_bgoe_speed_rates(capsys):
    load_benchmark("bgoe_speed.py").main(["earth_mars", "--count", "8", "--repeats", "1"])
    out = capsys.readouterr().out
    match = re.search(r"earth_mars tol .*?:\s+(\S+) /CPU-s,\s+(\S+) /wall-s \(batch \d+, 8;", out)
    assert match, out
    assert positive_finite(match.group(1)) and positive_finite(match.group(2))


# ------------------------------------------------------------------------------------- examples
def run_example(name: str, monkeypatch, tmp_path, capsys, *argv: str) -> str:
    path = ROOT / "examples" / name
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [str(path), *argv])
    runpy.run_path(str(path), run_name="__main__")
    return capsys.readouterr().out


def test_quickstart_flies_every_environment(monkeypatch, tmp_path, capsys):
    out = run_example("quickstart.py", monkeypatch, tmp_path, capsys)
    lines = [line for line in out.splitlines() if line.strip()]
    assert [line.split()[0] for line in lines] == ENV_IDS
    assert all("e_r =" in line and "return =" in line for line in lines)


def test_evaluate_zemzev_prints_the_tables(monkeypatch, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = run_example(
        "evaluate_zemzev.py", monkeypatch, tmp_path, capsys, "--samples", "2", "--png", "b.png"
    )
    assert "|---" in out and "EarthMars" in out
    assert (tmp_path / "b.png").stat().st_size > 0


def test_integrated_policy_example(monkeypatch, tmp_path, capsys):
    pytest.importorskip("torch")
    out = run_example("integrated_policy.py", monkeypatch, tmp_path, capsys)
    fractions = re.findall(r"^update (\d): \w+, m_f/m0 = ([\d.]+)$", out, re.M)
    assert [u for u, _ in fractions] == ["0", "1", "2"]
    assert all(0 < float(f) <= 1 for _, f in fractions)


def test_batched_integrated_policy_example(monkeypatch, tmp_path, capsys):
    out = run_example("batched_integrated_policy.py", monkeypatch, tmp_path, capsys)
    assert len(re.findall(r"^lane \d: ", out, re.M)) >= 16
    match = re.search(r"^(\d+) environment steps in [\d.]+ s \((\d+) us each\)$", out, re.M)
    assert match and int(match.group(1)) > 0 and int(match.group(2)) > 0


# ------------------------------------------------------------------------------------ baselines
def check_saved_network(path: Path, n_inputs: int, n_outputs: int) -> None:
    from spacegc_envs.gcnet import load_gcnet

    network, parameters, _ = load_gcnet(path)
    assert (network.n_inputs, network.n_outputs) == (n_inputs, n_outputs)
    assert parameters.shape == (network.n_parameters,) and np.isfinite(parameters).all()


def test_bc_smallest_run(tmp_path, capsys):
    bc = load_script(ROOT / "baselines" / "bc.py")
    bc.main(["--count", "20", "--epochs", "2", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    match = re.search(r"best validation loss (\S+); integrated episode: \w+, ", out)
    assert match and positive_finite(match.group(1)), out
    check_saved_network(tmp_path / "gcnet.npz", 7, 4)


@pytest.fixture(scope="module")
def ppo_quick_run(tmp_path_factory):
    """``ppo_sb3.py --quick --timings`` (3 updates, checkpoints every 2): the module, its directory, its
    printed output."""
    tmp_path = tmp_path_factory.mktemp("ppo_quick")
    ppo = load_script(ROOT / "baselines" / "ppo_sb3.py")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        arguments = ["--quick", "--n-envs", "2", "--checkpoint-every", "2", "--timings"]
        ppo.main([*arguments, "--out", str(tmp_path)])
    return ppo, tmp_path, printed.getvalue()


def test_ppo_sb3_quick_reports_a_return_or_no_episode(ppo_quick_run):
    ppo, tmp_path, out = ppo_quick_run
    assert re.search(
        r"mean return of the last 100 episodes: (no episode ended|\S+ after the first rollout, "
        r"\S+ at the end); nominal episode: \w+",
        out,
    ), out
    assert "nan" not in out
    # --timings, whose wrapped methods must not reach the pickled checkpoints
    assert re.search(r"timings per sample: env \S+ us .*; \d+ samples/s", out), out
    check_saved_network(tmp_path / "gcnet.npz", 7, 4)
    assert (tmp_path / "ppo_model.zip").exists()
    # The run's card and the checkpoint's (update 2 of 3) describe their own files.
    for card_path in (tmp_path / "card.json", tmp_path / "checkpoints" / "update_00002.json"):
        card = json.loads(card_path.read_text())
        npz = card_path.parent / card["network_file"]
        assert card["method"] == "ppo" and card["scenario"] == "psyche"
        assert card["sha256"] == hashlib.sha256(npz.read_bytes()).hexdigest()
        assert card["nominal"]["control_mode"] == "integrated"
    assert json.loads((tmp_path / "card.json").read_text())["training"]["updates"] == 3
    checkpoint = json.loads((tmp_path / "checkpoints" / "update_00002.json").read_text())
    assert checkpoint["training"]["updates"] == 2
    assert len(json.loads((tmp_path / "curve.json").read_text())) == 3
    # A checkpoint ships as ppo_<scenario>, its card checked; a PPO card is not a BC one.
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    checkpoint_card = tmp_path / "checkpoints" / "update_00002.json"
    select = load_script(ROOT / "baselines" / "select_checkpoint.py")
    dev_scores = shipped / "dev.json"
    checkpoint_npz = str(checkpoint_card.with_suffix(".npz"))
    select.main([checkpoint_npz, "--env", "psyche", "--samples", "1", "--output", str(dev_scores)])
    extra = {"selection": ppo.selection_summary(dev_scores)}
    npz = ppo.bc.ship(checkpoint_card, method="ppo", target=shipped, extra=extra)
    assert npz.name == "ppo_psyche.npz"
    card = json.loads((shipped / "ppo_psyche.json").read_text())
    assert card["network_file"] == npz.name
    assert card["selection"]["chosen"].endswith("update_00002.npz")
    assert card["selection"]["split"] == "dev" and "IC" in card["selection"]["chosen_dev_score"]
    with pytest.raises(ValueError, match="is a 'ppo' card, not 'bc'"):
        ppo.bc.ship(checkpoint_card, method="bc", target=shipped)


def record_env_options(monkeypatch, maker: str) -> list[dict]:
    """The keyword options of every ``gymnasium.<maker>`` call from now on, in order."""
    made: list[dict] = []
    original = getattr(gym, maker)

    def recording(env_id, **kwargs):
        made.append(kwargs)
        return original(env_id, **kwargs)

    monkeypatch.setattr(gym, maker, recording)
    return made


def test_ppo_sb3_trains_in_zero_order_hold_at_the_interval_given(tmp_path, capsys, monkeypatch):
    ppo = load_script(ROOT / "baselines" / "ppo_sb3.py")
    made = record_env_options(monkeypatch, "make")
    arguments = ["--quick", "--n-envs", "2", "--vec-env", "dummy", "--control-mode", "zoh"]
    ppo.main([*arguments, "--action-interval-s", "20", "--init", "bc", "--out", str(tmp_path)])
    assert "nan" not in capsys.readouterr().out
    # The two training lanes; the card's nominal flight comes after them.
    lanes = [k for k in made if "action_interval_s" in k]
    assert len(lanes) == 2
    assert all(k["control_mode"] == "zoh" and "network" not in k for k in lanes)
    assert all(k["action_interval_s"] == 20 for k in lanes)
    card = json.loads((tmp_path / "card.json").read_text())
    assert card["recipe"]["control_mode"] == "zoh"
    # Quick: 2 episodes of about t_ref / 20 s steps over the 2 lanes, per update.
    scenario = gym.make("SpaceGC/Psyche-v0").unwrapped.scenario
    per_update = 2 * round(scenario.reference_time_of_flight_s / 20) // 2 * 2
    assert card["training"]["samples_seen"] == 3 * per_update
    # The card still flies the network inside the dynamics.
    assert card["nominal"]["control_mode"] == "integrated"


def ppo_training_wrappers(*argv):
    """``ppo_sb3.uncertainty_wrappers`` of the recipe options ``argv`` on 67P."""
    ppo = load_script(ROOT / "baselines" / "ppo_sb3.py")
    parser = argparse.ArgumentParser()
    ppo.add_recipe_arguments(parser)
    parser.add_argument("--env", default="SpaceGC/67P-v0")
    return ppo.uncertainty_wrappers(parser.parse_args(list(argv)))


def test_ppo_training_errors_wrap_the_lanes_or_are_refused_with_the_reason():
    # In the protocol's kind order, whatever the order given.
    chosen = ppo_training_wrappers(
        "--initial-conditions",
        "IC",
        "--control-mode",
        "zoh",
        "--action-interval-s",
        "60",
        "--training-errors",
        "EX",
        "OD",
        "ZOH",
    )
    assert [type(w.__self__).__name__ for w in chosen] == [
        "InitialConditionPreset",
        "MissedThrustPreset",
        "OrbitDeterminationPreset",
        "ThrustExecutionPreset",
    ]
    assert ppo_training_wrappers() == []
    with pytest.raises(SystemExit, match="OD needs --control-mode zoh"):
        ppo_training_wrappers("--training-errors", "OD")
    with pytest.raises(SystemExit, match=r"per step of 60 s .* --action-interval-s 60"):
        ppo_training_wrappers("--training-errors", "ZOH")


@pytest.mark.parametrize(
    "kind_argv, option, scaled_fields, kept_fields, missing",
    [
        (
            ["--control-mode", "zoh", "--training-errors", "OD"],
            "--od-error-scale",
            ("position_error_m", "velocity_error_m_s"),
            ("period_s",),
            "give --training-errors OD too",
        ),
        (
            ["--initial-conditions", "IC"],
            "--ic-error-scale",
            ("position_error_m", "velocity_error_m_s", "mass_error_fraction"),
            (),
            "give --initial-conditions IC too",
        ),
    ],
)
def test_ppo_error_scale_curricula_scale_their_preset_and_need_it(
    kind_argv, option, scaled_fields, kept_fields, missing
):
    (scaled,) = ppo_training_wrappers(*kind_argv, option, "0.2")
    (preset,) = ppo_training_wrappers(*kind_argv)
    for name in scaled_fields:
        assert getattr(preset.__self__, name) > 0
        assert getattr(scaled.__self__, name) == pytest.approx(0.2 * getattr(preset.__self__, name))
    for name in kept_fields:
        assert getattr(scaled.__self__, name) == getattr(preset.__self__, name)
    with pytest.raises(SystemExit, match=missing):
        ppo_training_wrappers(option, "0.5")
    with pytest.raises(SystemExit, match=f"{option} must be a positive number, got -1"):
        ppo_training_wrappers(*kind_argv, option, "-1")


def test_a_run_resumed_goes_on_from_where_it_stopped(ppo_quick_run, tmp_path):
    ppo, run, _ = ppo_quick_run
    first = json.loads((run / "card.json").read_text())
    copies = [tmp_path / "a", tmp_path / "b"]
    for copy in copies:
        shutil.copytree(run, copy)
    # The second copy is as a stopped leg leaves it: its checkpoints rewrote curve.json past the
    # saved model, whose own curve the resume must go on from.
    stopped = json.loads((run / "curve.json").read_text())
    stopped += [dict(stopped[-1], update=4), dict(stopped[-1], update=5)]
    (copies[1] / "curve.json").write_text(json.dumps(stopped))
    for copy in copies:
        with contextlib.redirect_stdout(io.StringIO()):
            ppo.main(["--resume", str(copy), "--updates", "2", "--checkpoint-every", "2"])
    card = json.loads((copies[0] / "card.json").read_text())
    curve = json.loads((copies[0] / "curve.json").read_text())
    assert [p["update"] for p in curve] == [1, 2, 3, 4, 5]
    assert curve[:3] == json.loads((run / "curve.json").read_text())
    assert curve[3]["samples"] > curve[2]["samples"] and curve[3]["wall_s"] >= curve[2]["wall_s"]
    assert card["training"]["updates"] == 5
    assert card["training"]["samples_seen"] == curve[-1]["samples"]
    assert card["recipe"]["n_envs"] == 2 and card["seeds"] == first["seeds"]
    [leg] = card["earlier_legs"]
    assert leg["updates"] == 3 and leg["command"] == first["command"]
    assert card["reward_scaler"].startswith("restored from")
    assert (copies[0] / "checkpoints" / "update_00004.npz").is_file()
    # The same resume gives the same network; the first leg's is not it.
    np.testing.assert_array_equal(
        np.load(copies[0] / "gcnet.npz")["parameters"],
        np.load(copies[1] / "gcnet.npz")["parameters"],
    )
    resumed_stopped = json.loads((copies[1] / "curve.json").read_text())
    assert [p["update"] for p in resumed_stopped] == [1, 2, 3, 4, 5]
    assert card["sha256"] != first["sha256"]
    with pytest.raises(SystemExit, match=r"takes the recipe from its card\.json; do not give --lr"):
        ppo.main(["--resume", str(copies[0]), "--lr", "1e-3"])
    with pytest.raises(SystemExit, match=r"no card\.json"):
        ppo.main(["--resume", str(tmp_path / "nothing_here")])


def test_a_run_stopped_by_an_error_goes_on_from_its_last_checkpoint(
    ppo_quick_run, tmp_path, monkeypatch
):
    ppo, run, _ = ppo_quick_run
    copy = tmp_path / "stopped"
    shutil.copytree(run, copy)
    write_checkpoint = ppo.PolicyCard.write_checkpoint
    calls = []

    def fail_on_the_second(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("the integration failed")
        return write_checkpoint(self, *args, **kwargs)

    monkeypatch.setattr(ppo.PolicyCard, "write_checkpoint", fail_on_the_second)
    with (
        pytest.raises(RuntimeError, match="integration failed"),
        contextlib.redirect_stdout(io.StringIO()),
    ):
        ppo.main(["--resume", str(copy), "--updates", "3", "--checkpoint-every", "1"])
    card = json.loads((copy / "card.json").read_text())
    assert card["training"]["updates"] == 4  # the first checkpoint's state, not the leg's start
    monkeypatch.setattr(ppo.PolicyCard, "write_checkpoint", write_checkpoint)
    with contextlib.redirect_stdout(io.StringIO()):
        ppo.main(["--resume", str(copy), "--updates", "1"])
    curve = json.loads((copy / "curve.json").read_text())
    assert [p["update"] for p in curve] == [1, 2, 3, 4, 5]
    assert [
        leg["updates"] for leg in json.loads((copy / "card.json").read_text())["earlier_legs"]
    ] == [3, 4]
    # Resumed without --checkpoint-every, a leg checkpoints as the run last did (every update).
    with contextlib.redirect_stdout(io.StringIO()):
        ppo.main(["--resume", str(copy), "--updates", "1"])
    assert (copy / "checkpoints" / "update_00006.npz").is_file()
    assert json.loads((copy / "card.json").read_text())["recipe"]["checkpoint_every"] == 1


def test_learning_curves_summarise_and_plot_the_runs(ppo_quick_run, tmp_path, capsys):
    _, run, _ = ppo_quick_run
    curves = load_script(ROOT / "baselines" / "learning_curves.py")
    curves.main([str(run), str(run / "curve.json"), "--out", str(tmp_path / "c.png")])
    out = capsys.readouterr().out
    assert re.search(r": 3 updates, [\d,]+ samples, .*converged \d+\.\d %", out), out
    assert "median" in out and "over 2 runs" in out
    assert (tmp_path / "c.png").stat().st_size > 10_000
    # Labelled groups: a median per group of two or more.
    curves.main(
        [f"a={run}", f"a={run / 'curve.json'}", f"b={run}", "--out", str(tmp_path / "g.png")]
    )
    out = capsys.readouterr().out
    assert out.count("a: return: median") == 1 and "b: return" not in out
    assert (tmp_path / "g.png").stat().st_size > 10_000
    # The median across runs is taken over the runs that reached each update.
    median = curves.median_across([np.array([1.0, 2.0, 3.0]), np.array([3.0, np.nan])])
    np.testing.assert_array_equal(median, [2.0, 2.0, 3.0])


def test_select_checkpoint_scores_on_the_dev_split(ppo_quick_run, tmp_path, capsys):
    _, run, _ = ppo_quick_run
    select = load_script(ROOT / "baselines" / "select_checkpoint.py")
    output = tmp_path / "dev.json"
    select.main([str(run), "--env", "psyche", "--samples", "1", "--output", str(output)])
    record = json.loads(output.read_text())
    scored = [Path(s["network"]).name for s in record["scores"]]
    assert scored == ["update_00002.npz", "gcnet.npz"]
    assert record["split"] == "dev" and record["best"] in [s["network"] for s in record["scores"]]
    assert set(record["scores"][0]["score"]) == {"nominal", "IC", "ZOH", "OD", "EX"}
    assert "best on the dev split" in capsys.readouterr().out
    # Scored again into the same file: nothing is flown again (the scores are reused as they are).
    select.dev_score = None  # would fail if called
    select.main([str(run), "--env", "psyche", "--samples", "1", "--output", str(output)])
    assert json.loads(output.read_text())["scores"] == record["scores"]
    # The quick run's nominal episodes do not converge (their cards say so): nothing to score.
    assert not any(select.nominal_converged(run / "checkpoints" / n) for n in scored[:1])
    with pytest.raises(SystemExit, match="no network's nominal episode converged"):
        select.main([str(run), "--env", "psyche", "--converged-nominal-only"])


def test_select_checkpoint_screens_by_training_convergence(tmp_path):
    select = load_script(ROOT / "baselines" / "select_checkpoint.py")
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    shares = [10, 10, 90, 90, 90, 90, 90, 90, 20, 20, 20, 20, None, 60, 60, 60, 60, 60, 0, 0]
    curve = [{"update": i + 1, "converged_percent": c} for i, c in enumerate(shares)]
    (run / "curve.json").write_text(json.dumps(curve))
    for update in (5, 10, 15, 20):
        (run / "checkpoints" / f"update_{update:05d}.npz").write_bytes(b"")
    # Checkpoint N averages updates N - 2 .. N + 2 (the curve's points N - 3 .. N + 1).
    assert select.training_convergence(curve, run / "checkpoints" / "update_00005.npz") == 90
    assert select.training_convergence(curve, run / "checkpoints" / "update_00015.npz") == 60
    picked = select.networks_of([run], every=1, top_by_training=2)
    assert [p.name for p in picked] == ["update_00005.npz", "update_00015.npz", "update_00020.npz"]
    assert len(select.networks_of([run], every=1)) == 4


def test_ppo_torchrl_quick_reports_a_return_or_no_episode(tmp_path, capsys):
    pytest.importorskip("torchrl")
    ppo = load_script(ROOT / "baselines" / "ppo_torchrl.py")
    ppo.main(["--quick", "--n-envs", "2", "--checkpoint-every", "2", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert re.search(
        r"\((no episode ended|mean return of the last 100 training episodes: \S+)\); "
        r"nominal episode: \w+",
        out,
    ), out
    assert "nan" not in out
    check_saved_network(tmp_path / "gcnet.npz", 7, 4)
    card = json.loads((tmp_path / "card.json").read_text())
    assert card["method"] == "ppo" and card["training"]["algorithm"] == "TorchRL PPO"
    assert card["training"]["updates"] == 3
    assert (tmp_path / "checkpoints" / "update_00002.json").is_file()
    assert len(json.loads((tmp_path / "curve.json").read_text())) == 3


def test_ppo_torchrl_trains_in_zero_order_hold(tmp_path, capsys, monkeypatch):
    pytest.importorskip("torchrl")
    ppo = load_script(ROOT / "baselines" / "ppo_torchrl.py")
    made = record_env_options(monkeypatch, "make_vec")
    arguments = ["--quick", "--n-envs", "2", "--control-mode", "zoh", "--action-interval-s", "20"]
    ppo.main([*arguments, "--out", str(tmp_path)])
    assert "nan" not in capsys.readouterr().out
    assert [(k["control_mode"], k["action_interval_s"]) for k in made] == [("zoh", 20.0)]
    check_saved_network(tmp_path / "gcnet.npz", 7, 4)


def test_render_speed_table(capsys):
    pytest.importorskip("matplotlib")
    if not (ROOT / "benchmarks" / "render_speed.py").exists():
        pytest.skip("no benchmarks/render_speed.py in this checkout")
    assert (
        load_benchmark("render_speed.py").main(["--frames", "1", "--envs", "SpaceGC/67P-v0"]) == 0
    )
    (line,) = [line for line in capsys.readouterr().out.splitlines() if line.startswith("Space")]
    env_id, first, median, shape = line.split()
    assert env_id == "SpaceGC/67P-v0" and positive_finite(first) and positive_finite(median)
    assert re.fullmatch(r"\d+x\d+x[34]", shape)


# ------------------------------------------------------------------------------------ the rule
def test_every_script_has_a_smoke_test():
    """Each script in benchmarks/, examples/, baselines/ is run by a test: here, or (for a script
    that another test file covers) named in that file."""
    scripts = sorted(
        p.name
        for folder in ("benchmarks", "examples", "baselines")
        for p in (ROOT / folder).glob("*.py")
    )
    tests = "".join(path.read_text() for path in sorted(TESTS.glob("test_*.py")))
    assert [name for name in scripts if name not in tests] == []
