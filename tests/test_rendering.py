"""Figures: render() frames, the demo's figure, the evaluation bundle's zoom, the speed script."""

from __future__ import annotations

import gc
import itertools
import re
import subprocess
import sys
import weakref
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from matplotlib.patches import PathPatch

import spacegc_envs  # noqa: F401
from spacegc_envs import rendering
from spacegc_envs.demo import build_demo_figure, fly, save_demo_figure
from spacegc_envs.evaluation import ZemZevPolicy, evaluate
from spacegc_envs.evaluation.plots import bundle_figure, plot_bundle, relative_positions_m
from spacegc_envs.guidance import ZemZevGuidance
from spacegc_envs.scenarios import ASTRONOMICAL_UNIT_M
from spacegc_envs.targets import scenario_target

ROOT = Path(__file__).resolve().parents[1]


def _fly_rendering(env_id, steps):
    env = gym.make(env_id, render_mode="rgb_array")
    guidance = ZemZevGuidance(env.unwrapped.scenario)
    observation, info = env.reset(seed=0)
    frames, env.step_ends = [], [observation]
    for _ in range(steps):
        observation, _, terminated, truncated, info = env.step(
            guidance(observation, info["time_of_flight_s"])
        )
        frames.append(env.render())
        env.step_ends.append(observation)
        if terminated or truncated:
            break
    return env, frames


@pytest.mark.parametrize("env_id", ["SpaceGC/GTOC11-v0", "SpaceGC/EarthMars-v0"])
def test_render_frames_are_rgb_images_that_follow_the_path(env_id):
    env, frames = _fly_rendering(env_id, 6)
    for image in frames:
        assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
        assert image.shape == frames[0].shape
    # The path grows: each frame differs from the one before.
    assert all((a != b).any() for a, b in itertools.pairwise(frames))
    # A new episode draws from its start again (and still renders).
    env.reset(seed=0)
    again = env.render()
    assert again.shape == frames[0].shape and (again != frames[-1]).any()


def test_render_reuses_one_figure_per_environment():
    env, _ = _fly_rendering("SpaceGC/EarthMars-v0", 2)
    target = env.unwrapped._target
    renderer = rendering._RENDERERS[target]
    env.step(env.action_space.sample())
    env.render()
    assert rendering._RENDERERS[target] is renderer
    # The figure goes with its environment.
    alive = weakref.ref(renderer)
    env.close()
    del env, target, renderer
    gc.collect()
    assert alive() is None


def test_gtoc11_dense_path_is_longer_than_the_step_count():
    env, frames = _fly_rendering("SpaceGC/GTOC11-v0", 5)
    path = np.array(env.unwrapped._trajectory)
    assert len(path) > 2 * (len(frames) + 1)
    # Consecutive dense points are much closer than the 30-day step ends (~1 AU apart).
    dense = np.linalg.norm(np.diff(path[:, :3], axis=0), axis=1)
    coarse = np.linalg.norm(np.diff(np.array(env.step_ends)[:, :3], axis=0), axis=1)
    assert dense.max() < 0.25 * coarse.max()


@pytest.fixture(scope="module")
def demo_flights():
    flights = []
    for env_id in ("SpaceGC/GTOC11-v0", "SpaceGC/EarthMars-v0", "SpaceGC/Psyche-v0"):
        env, states, info, _, _ = fly(env_id, dense=True)
        flights.append((env, states, info))
    return flights


def test_demo_figure_has_legends_human_titles_and_outcomes(demo_flights, tmp_path):
    figure = build_demo_figure(demo_flights)
    columns = figure.subfigs
    assert len(columns) == 3
    titles = [column.get_suptitle() for column in columns]
    assert titles[0].startswith("GTOC11 rendezvous")
    assert titles[1].startswith("Earth\N{EN DASH}Mars rendezvous")
    assert titles[2].startswith("Psyche landing")
    texts = " ".join(titles + [ax.get_title() for column in columns for ax in column.axes])
    assert "earth_mars" not in texts and "gtoc11" not in texts
    for column, (_, _, info) in zip(columns, demo_flights, strict=True):
        assert column.legends and column.legends[0].get_texts()
        top = column.axes[0]
        assert "time of flight" in top.get_title() and "$e_r$" in top.get_title()
        assert f"{info['final_mass_fraction']:.4f}" in top.get_title()
        for ax in column.axes:
            assert ax.get_xlabel().endswith(("[AU]", "[km]"))
            assert ax.get_aspect() == 1.0
    # The landing's body outline is drawn.
    assert any(isinstance(p, PathPatch) for p in columns[2].axes[0].patches)
    path = tmp_path / "demo.png"
    save_demo_figure(figure, path)
    assert path.stat().st_size > 20_000


def test_demo_marks_mars_where_it_is_at_arrival(demo_flights):
    figure = build_demo_figure(demo_flights)
    env, _, info = demo_flights[1]
    scenario = env.scenario
    arrival = env._target.state_at(info["time_of_flight_s"] / scenario.units.time_s)[0]
    arrival_au = arrival * scenario.units.length_m / ASTRONOMICAL_UNIT_M
    departure_au = env._target.state_at(0.0)[0] * scenario.units.length_m / ASTRONOMICAL_UNIT_M
    for ax, (i, j, _, _) in zip(figure.subfigs[1].axes, rendering.PROJECTIONS, strict=True):
        (marker,) = [line for line in ax.lines if line.get_label() == rendering.LABEL_MARS_ARRIVAL]
        xy = np.array([marker.get_xdata()[0], marker.get_ydata()[0]])
        assert np.allclose(xy, arrival_au[[i, j]], atol=1e-9)
        assert np.linalg.norm(xy - departure_au[[i, j]]) > 0.5  # Mars moved well away
    # The spacecraft ends inside the convergence sphere of that Mars.
    final_au = demo_flights[1][1][-1, :3] * scenario.units.length_m / ASTRONOMICAL_UNIT_M
    radius_au = scenario.convergence_position_m / ASTRONOMICAL_UNIT_M
    assert np.linalg.norm(final_au - arrival_au) <= radius_au * (1 + 1e-6)


def _limits_m(ax):
    unit = re.search(r"\[(.+)\]$", ax.get_xlabel()).group(1)
    scale = rendering.unit_in_m(unit)
    return np.array([ax.get_xlim(), ax.get_ylim()]) * scale


@pytest.mark.parametrize("env", ["earth_mars", "psyche"])
def test_bundle_zoom_is_a_zoom_that_holds_the_final_positions(env, tmp_path):
    result = evaluate(
        ZemZevPolicy(), env, kinds=["nominal", "IC"], samples=2, processes=1, progress=False
    )
    figure = bundle_figure(result)
    figure.draw_without_rendering()  # the limits as saved (equal aspect applied)
    scenario = result.scenario
    target = scenario_target(scenario)
    runs = result.of_kind("IC") + result.of_kind("nominal")
    finals = np.array([relative_positions_m(r, scenario, target)[-1] for r in runs])
    for full, zoom, (i, j, _, _) in zip(
        figure.full_axes, figure.zoom_axes, rendering.PROJECTIONS, strict=True
    ):
        full_m, zoom_m = _limits_m(full), _limits_m(zoom)
        assert (np.ptp(zoom_m, axis=1) < 0.2 * np.ptp(full_m, axis=1)).all()
        assert (np.ptp(zoom_m, axis=1) >= 2 * scenario.convergence_position_m).all()
        for point in finals[:, [i, j]]:
            assert (zoom_m[:, 0] <= point).all() and (point <= zoom_m[:, 1]).all()
    if env == "psyche":  # the body's section, in the full and the zoom panels
        for ax in (*figure.full_axes, *figure.zoom_axes):
            assert any(isinstance(p, PathPatch) for p in ax.patches)
    path = tmp_path / "bundle.png"
    assert plot_bundle(result, str(path)) == str(path) and path.stat().st_size > 20_000


def test_render_speed_script_runs_and_prints_timings():
    out = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "render_speed.py"),
            "--frames",
            "2",
            "--envs",
            "SpaceGC/EarthMars-v0",
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    ).stdout
    row = next(line for line in out.splitlines() if line.startswith("SpaceGC/EarthMars-v0"))
    first, median = (float(x) for x in row.split()[1:3])
    assert first > 0 and median > 0


def test_render_with_a_time_draws_the_moving_target_and_the_clock():
    env, frames = _fly_rendering("SpaceGC/EarthMars-v0", 3)
    base = env.unwrapped
    args = (base.scenario, base.rendered_path(), base._target, base.surface_for_plots())
    # render() passes the env's time: its frame is the plot with the time.
    with_time = rendering.plot_trajectory(*args, time=base._integrator.time)
    renderer = rendering._RENDERERS[base._target]
    assert renderer.clock and len(renderer._targets[0].get_xdata()) == 1
    np.testing.assert_array_equal(with_time, frames[-1])
    without_time = rendering.plot_trajectory(*args)
    assert without_time.shape == frames[-1].shape and (without_time != frames[-1]).any()
