"""Learning curves of PPO runs, every seed drawn and their median: return and convergence rate
against samples seen.

    python baselines/learning_curves.py runs/ppo/psyche_ic_s0 runs/ppo/psyche_ic_s1 \\
        runs/ppo/psyche_ic_s2 --title "Psyche, PPO from scratch under IC" --out curves.png

    python baselines/learning_curves.py "paper's reward=runs/ppo/a_s0" "paper's reward=runs/ppo/a_s1" \
        "longer arcs=runs/ppo/b_s0" "longer arcs=runs/ppo/b_s1" --out compare.png

Each run directory holds the ``curve.json`` that ``baselines/ppo_sb3.py`` and
``baselines/ppo_torchrl.py`` write (one point per update: samples, the mean return of the last 100
episodes, the share of the update's finished training episodes that converged). ``LABEL=DIR``
puts runs in groups (a recipe's seeds): each group gets one colour and its median, taken across
its runs at each update index over the runs that reached it, so a seed that stopped early does
not shorten the others. Prints, per run and per group as median [min, max], the last point's
figures.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

# The return axis is linear within +-this of zero and logarithmic beyond, when returns reach
# ten times further.
RETURN_LINEAR_THRESHOLD = 100.0


def read_curve(run: Path) -> list[dict]:
    path = run / "curve.json" if run.is_dir() else run
    curve = json.loads(path.read_text())
    if not curve:
        raise SystemExit(f"{path}: an empty curve (no update finished)")
    return curve


def smoothed(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over ``window`` updates (NaN where a rollout had no finished episode)."""
    out = np.full(len(values), np.nan)
    for i in range(len(values)):
        chunk = values[max(0, i - window + 1) : i + 1]
        chunk = chunk[np.isfinite(chunk)]
        if chunk.size:
            out[i] = chunk.mean()
    return out


def column(curve: list[dict], key: str) -> np.ndarray:
    return np.array([np.nan if p[key] is None else float(p[key]) for p in curve])


def median_across(arrays: list[np.ndarray]) -> np.ndarray:
    """Per index, the median over the arrays long enough to have it."""
    longest = max(len(a) for a in arrays)
    out = np.full(longest, np.nan)
    for i in range(longest):
        here = [a[i] for a in arrays if i < len(a) and np.isfinite(a[i])]
        if here:
            out[i] = float(np.median(here))
    return out


def summary(runs: list[Path], curves: list[list[dict]], window: int, labels=None) -> list[str]:
    labels = labels or [""] * len(runs)
    lines = []
    finals: dict[str, list[tuple]] = {}
    for run, curve, label in zip(runs, curves, labels, strict=True):
        converged = smoothed(column(curve, "converged_percent"), window)[-1]
        last = curve[-1]
        finals.setdefault(label, []).append((last["mean_return_last_100"], converged))
        lines.append(
            f"{(label + ': ') if label else ''}{run}: {len(curve)} updates, "
            f"{last['samples']:,} samples, {last['wall_s']:.0f} s; return (last 100 episodes) "
            f"{last['mean_return_last_100']:.4g}; converged {converged:.1f} % (training "
            f"episodes, last {window} updates)"
        )
    for label, group in finals.items():
        if len(group) < 2:
            continue
        for k, name in ((0, "return"), (1, "converged %")):
            values = np.array([f[k] for f in group], dtype=float)
            lines.append(
                f"{(label + ': ') if label else ''}{name}: median {np.median(values):.4g} "
                f"[min {values.min():.4g}, max {values.max():.4g}] over {len(values)} runs"
            )
    return lines


def plot(runs, curves, out: Path, title: str, window: int, labels=None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = labels or [""] * len(runs)
    fig, (ax_return, ax_converged) = plt.subplots(1, 2, figsize=(11, 4))
    groups = list(dict.fromkeys(labels))
    returns_drawn: list[list[np.ndarray]] = []
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for g, group in enumerate(groups):
        members = [(r, c) for r, c, lab in zip(runs, curves, labels, strict=True) if lab == group]
        colour = colours[g % len(colours)] if len(groups) > 1 else None
        returns, rates = [], []
        returns_drawn.append(returns)
        for run, curve in members:
            samples = column(curve, "samples") / 1e6
            returns.append(column(curve, "mean_return_last_100"))
            rates.append(smoothed(column(curve, "converged_percent"), window))
            thin = {"lw": 0.7, "alpha": 0.45, "color": colour}
            name = None if len(groups) > 1 else run.name
            ax_return.plot(samples, returns[-1], label=name, **thin)
            ax_converged.plot(samples, rates[-1], label=name, **thin)
        if len(members) > 1 or len(groups) > 1:
            samples = column(max((c for _, c in members), key=len), "samples") / 1e6
            name = f"{group} (median of {len(members)})" if group else "median"
            bold = {"lw": 1.8, "color": colour or "k"}
            ax_return.plot(samples, median_across(returns), label=name, **bold)
            ax_converged.plot(samples, median_across(rates), label=name, **bold)
    # Returns spanning orders of magnitude (escapes next to landings) need a log-like axis; a
    # symlog axis over returns that all lie inside its linear part gets only its limits as ticks.
    drawn = [r for group in returns_drawn for r in group if np.isfinite(r).any()]
    span = max((float(np.nanmax(np.abs(r))) for r in drawn), default=0.0)
    if span > 10 * RETURN_LINEAR_THRESHOLD:
        ax_return.set_yscale("symlog", linthresh=RETURN_LINEAR_THRESHOLD)
    ax_return.set_ylabel("mean return of the last 100 episodes")
    ax_converged.set_ylabel(f"training episodes converged, %\n(mean of {window} updates)")
    ax_converged.set_ylim(-2, 102)
    for ax in (ax_return, ax_converged):
        ax.set_xlabel("samples seen (millions)")
        ax.grid(alpha=0.3)
    ax_converged.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def split_label(argument: str) -> tuple[str, Path]:
    """``"LABEL=DIR"`` or ``"DIR"``."""
    label, sep, path = argument.rpartition("=")
    return (label, Path(path)) if sep else ("", Path(argument))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "runs", nargs="+", help="run directories (or curve.json files), each DIR or LABEL=DIR"
    )
    parser.add_argument("--out", type=Path, default=None, help="PNG to write (default: none)")
    parser.add_argument("--title", default="PPO learning curves")
    parser.add_argument(
        "--window", type=int, default=20, help="updates averaged for the convergence rate"
    )
    args = parser.parse_args(argv)
    labels, runs = zip(*(split_label(a) for a in args.runs), strict=True)
    curves = [read_curve(run) for run in runs]
    for line in summary(list(runs), curves, args.window, list(labels)):
        print(line)
    if args.out is not None:
        plot(list(runs), curves, args.out, args.title, args.window, list(labels))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
