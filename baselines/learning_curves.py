"""Learning curves of PPO runs, every seed drawn and their median: return and convergence rate
against samples seen.

    python baselines/learning_curves.py runs/ppo/psyche_ic_s0 runs/ppo/psyche_ic_s1 \\
        runs/ppo/psyche_ic_s2 --title "Psyche, PPO from scratch under IC" --out curves.png

Each run directory holds the ``curve.json`` that ``baselines/ppo_sb3.py`` writes (one point per
update: samples, the mean return of the last 100 episodes, the share of the update's finished
training episodes that converged). The median is taken across runs at each update index, over
the runs that reached it, so a seed that stopped early does not shorten the others. Prints, per
run and as median [min, max], the last point's figures.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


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


def summary(runs: list[Path], curves: list[list[dict]], window: int) -> list[str]:
    lines = []
    finals = []
    for run, curve in zip(runs, curves, strict=True):
        converged = smoothed(column(curve, "converged_percent"), window)[-1]
        last = curve[-1]
        finals.append((last["samples"], last["mean_return_last_100"], converged, last["wall_s"]))
        lines.append(
            f"{run}: {len(curve)} updates, {last['samples']:,} samples, "
            f"{last['wall_s']:.0f} s; return (last 100 episodes) {last['mean_return_last_100']:.4g}; "
            f"converged {converged:.1f} % (training episodes, last {window} updates)"
        )
    if len(curves) > 1:
        for k, name in ((1, "return"), (2, "converged %")):
            values = np.array([f[k] for f in finals], dtype=float)
            lines.append(
                f"{name}: median {np.median(values):.4g} [min {values.min():.4g}, "
                f"max {values.max():.4g}] over {len(values)} runs"
            )
    return lines


def plot(runs, curves, out: Path, title: str, window: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_return, ax_converged) = plt.subplots(1, 2, figsize=(11, 4))
    returns, rates = [], []
    for run, curve in zip(runs, curves, strict=True):
        samples = column(curve, "samples") / 1e6
        ret = column(curve, "mean_return_last_100")
        rate = smoothed(column(curve, "converged_percent"), window)
        returns.append(ret)
        rates.append(rate)
        ax_return.plot(samples, ret, lw=0.8, alpha=0.5, label=run.name)
        ax_converged.plot(samples, rate, lw=0.8, alpha=0.5, label=run.name)
    longest = max(curves, key=len)
    samples = column(longest, "samples") / 1e6
    if len(curves) > 1:
        ax_return.plot(samples, median_across(returns), color="k", lw=1.8, label="median")
        ax_converged.plot(samples, median_across(rates), color="k", lw=1.8, label="median")
    ax_return.set_yscale("symlog", linthresh=100.0)
    ax_return.set_ylabel("mean return of the last 100 episodes")
    ax_converged.set_ylabel(f"training episodes converged, % (mean of {window} updates)")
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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories (or curve.json files)")
    parser.add_argument("--out", type=Path, default=None, help="PNG to write (default: none)")
    parser.add_argument("--title", default="PPO learning curves")
    parser.add_argument(
        "--window", type=int, default=20, help="updates averaged for the convergence rate"
    )
    args = parser.parse_args(argv)
    curves = [read_curve(run) for run in args.runs]
    for line in summary(args.runs, curves, args.window):
        print(line)
    if args.out is not None:
        plot(args.runs, curves, args.out, args.title, args.window)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
