"""``spacegc-envs leaderboard``: rank benchmark records (:mod:`~spacegc_envs.evaluation.records`).

::

    spacegc-envs leaderboard results/ --output LEADERBOARD.md [--protocol paper-v1] [--split test]

reads every ``DIR/*.json`` (not sub-folders), validates each (schema and recomputed summaries)
and refuses, with exit status 2, one line ``spacegc-envs leaderboard: error: <file>: <field>:
<problem>`` and nothing written, a corrupt record or one made under another protocol version than
``--protocol`` (records of different versions are never ranked together). Records of the other
split are left out (and counted in the text). The Markdown has:

* per environment, a table ranked by x-convergence (converged in full state) averaged over the
  five kinds, a kind the record lacks counting as 0 (and shown as "—": a record is credited for
  what it was flown on, so a nominal-only record cannot outrank a full one), ties broken by the nominal optimality residual, smallest first
  (a negative residual, better than the reference optimum, ranks above zero; none ranks last),
  then by policy name and file name. Reference-optimum entries (every kind's control mode
  ``reference``, nothing flown) are listed first, marked ``ref``, and not ranked. Each kind's cell is its x-convergence with the 95 % Wilson
  score interval over its episodes.
* an aggregate across environments, computed with rliable: the *task score* of a record on a
  task (environment, kind) is its x-convergence fraction on that task, and its aggregate is the
  interquartile mean of its task scores (:func:`rliable.metrics.aggregate_iqm`: the mean of the
  middle 50 %, robust to one environment being far easier or harder than the rest). The 95 %
  interval is rliable's stratified percentile bootstrap
  (:func:`rliable.library.get_interval_estimates`): each task's episodes, the "runs", are resampled
  with replacement within that task, and the IQM of the resampled task scores recomputed; so it is
  the uncertainty from the finite Monte Carlo sample of episodes (not from training seeds). The
  nominal case is one episode, a constant column in the bootstrap. The bootstrap is seeded
  (:data:`BOOTSTRAP_SEED`), so the same records give byte-identical Markdown. Every record is
  aggregated over the union of all records' tasks, a task it lacks scoring 0 (a constant column):
  so the IQMs are over the same tasks and comparable, and a record is never ranked by what it was
  not flown on (an earlier rule, aggregating each record on its own tasks and ranking fuller
  coverage first, put a policy with an IQM of 0 above one with 96.5).

The output (``--output``, else stdout) is written atomically. ``pip install
"spacegc-envs[leaderboard]"`` installs rliable.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from spacegc_envs.cli_arguments import int_at_least
from spacegc_envs.evaluation.records import RecordError, atomic_write_text, load_record
from spacegc_envs.wrappers.presets import EVALUATION_KINDS

PROG = "spacegc-envs leaderboard"
DEFAULT_PROTOCOL = "paper-v1"
SPLITS = ("dev", "test")
BOOTSTRAP_SEED = 20250101
DEFAULT_BOOTSTRAP_REPS = 10000
EXIT_ERROR = 2
MISSING = "—"
REFERENCE_RANK = "ref"
# Known environments in the suite's order; any other id follows, sorted.
ENV_ORDER = ("SpaceGC/GTOC11-v0", "SpaceGC/EarthMars-v0", "SpaceGC/Psyche-v0", "SpaceGC/67P-v0")


class LeaderboardError(ValueError):
    """Records that cannot be ranked together (the message names the file and the field)."""


# --------------------------------------------------------------------------------------------
# Loading


def load_records(
    directory: str | Path, protocol: str = DEFAULT_PROTOCOL
) -> list[tuple[str, dict[str, Any]]]:
    """(file name, record) of every ``directory/*.json``, sorted by name, each validated and of
    ``protocol``; raises :class:`RecordError` or :class:`LeaderboardError` on the first that is
    not."""
    directory = Path(directory)
    if not directory.is_dir():
        raise LeaderboardError(f"{directory}: not a directory")
    paths = sorted(p for p in directory.glob("*.json") if p.is_file())
    if not paths:
        raise LeaderboardError(f"{directory}: no records (*.json) in it")
    records = []
    for path in paths:
        record = load_record(path)
        if record["protocol"] != protocol:
            raise LeaderboardError(
                f"{path}: protocol: {record['protocol']!r} is not the protocol ranked here, "
                f"{protocol!r} (records of different protocol versions are never ranked together; "
                "see --protocol)"
            )
        records.append((path.name, record))
    return records


# --------------------------------------------------------------------------------------------
# Ranking


def _env_key(env_id: str) -> tuple[int, str]:
    return (ENV_ORDER.index(env_id), "") if env_id in ENV_ORDER else (len(ENV_ORDER), env_id)


def _competition_ranks(keys: Sequence[Any]) -> list[int]:
    """1, 2, 2, 4 ...: equal keys (already sorted) share a rank."""
    ranks: list[int] = []
    for i, key in enumerate(keys):
        ranks.append(ranks[-1] if i and key == keys[i - 1] else i + 1)
    return ranks


def is_reference(env: Mapping[str, Any]) -> bool:
    """Whether an environment block is a reference-optimum entry (every kind's control mode
    ``"reference"``: the stored optimal trajectory, nothing flown): shown, never ranked."""
    return all(k["control_mode"] == "reference" for k in env["kinds"].values())


def environment_rows(
    records: Sequence[tuple[str, Mapping[str, Any]]], env_id: str
) -> list[dict[str, Any]]:
    """The rows of one environment's table: reference-optimum entries first (rank
    :data:`REFERENCE_RANK`), then the ranked records (see the module docstring for the order)."""
    rows = []
    for name, record in records:
        env = next((e for e in record["environments"] if e["env_id"] == env_id), None)
        if env is None:
            continue
        summary = env["summary"]
        # A kind the record lacks counts as 0: credit only for what was flown.
        x = [summary[k]["converged_percent"] if k in summary else 0.0 for k in EVALUATION_KINDS]
        nominal = summary.get("nominal")
        residual = None if nominal is None else nominal["optimality_residual_percent_mean"]
        rows.append(
            {
                "file": name,
                "policy": record["policy"]["name"],
                "samples": record["samples"],
                "summary": summary,
                "mean_x_percent": float(np.mean(x)),
                "residual_percent": residual,
                "reference": is_reference(env),
            }
        )

    def key(row):
        residual = math.inf if row["residual_percent"] is None else row["residual_percent"]
        return (-row["mean_x_percent"], residual)

    rows.sort(key=lambda row: (not row["reference"], *key(row), row["policy"], row["file"]))
    ranked = [row for row in rows if not row["reference"]]
    for row, rank in zip(ranked, _competition_ranks([key(row) for row in ranked]), strict=True):
        row["rank"] = rank
    for row in rows:
        row.setdefault("rank", REFERENCE_RANK)
    return rows


def _task_matrix(record: Mapping[str, Any]) -> tuple[list[tuple[str, str]], np.ndarray]:
    """The tasks (env_id, kind) of a record and its (samples x tasks) matrix of x-convergence
    indicators; the nominal case's one episode fills its column (a constant column)."""
    tasks, columns = [], []
    n = record["samples"]
    flown = [e for e in record["environments"] if not is_reference(e)]
    for env in sorted(flown, key=lambda e: _env_key(e["env_id"])):
        for kind in EVALUATION_KINDS:
            rows = sorted(
                (r for r in env["episodes"] if r["kind"] == kind), key=lambda r: r["sample"]
            )
            if not rows:
                continue
            values = np.array([float(r["converged"]) for r in rows])
            if len(values) == 1:
                values = np.full(n, values[0])
            tasks.append((env["env_id"], kind))
            columns.append(values)
    return tasks, (np.stack(columns, axis=1) if columns else np.zeros((n, 0)))


def _iqm_of_task_scores(matrix: np.ndarray) -> np.ndarray:
    from rliable import metrics

    return np.array([metrics.aggregate_iqm(matrix.mean(axis=0))])


def _import_rliable():
    try:
        from rliable import library, metrics
    except Exception as error:  # ImportError, or a dependency that fails on import
        raise LeaderboardError(
            "the aggregate across environments needs rliable: pip install "
            f'"spacegc-envs[leaderboard]" (importing it failed: {type(error).__name__}: {error})'
        ) from None
    return library, metrics


def aggregate_rows(
    records: Sequence[tuple[str, Mapping[str, Any]]],
    reps: int = DEFAULT_BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[list[dict[str, Any]], int]:
    """The ranked rows of the aggregate table and the number of tasks in the records' union."""
    library, _ = _import_rliable()
    matrices, tasks_of = {}, {}
    for name, record in records:
        tasks_of[name], matrices[name] = _task_matrix(record)
    union = sorted(
        {task for tasks in tasks_of.values() for task in tasks},
        key=lambda task: (_env_key(task[0]), EVALUATION_KINDS.index(task[1])),
    )
    rows = []
    for name, record in records:
        if not tasks_of[name]:  # reference-optimum entries only: nothing flown to aggregate
            continue
        # Over the union of tasks, a missing one a constant column of zeros.
        column = {task: matrices[name][:, i] for i, task in enumerate(tasks_of[name])}
        missing = np.zeros(record["samples"])
        matrix = np.stack([column.get(task, missing) for task in union], axis=1)
        # rliable's StratifiedBootstrap draws from numpy's global generator (np.random.choice),
        # whatever random_state says: seed it per record, then put the caller's state back.
        state = np.random.get_state()  # noqa: NPY002 (rliable uses the legacy global generator)
        try:
            np.random.seed(seed)  # noqa: NPY002
            points, intervals = library.get_interval_estimates(
                {name: matrix}, _iqm_of_task_scores, method="percentile", reps=reps
            )
        finally:
            np.random.set_state(state)  # noqa: NPY002
        rows.append(
            {
                "file": name,
                "policy": record["policy"]["name"],
                "tasks": len(tasks_of[name]),
                "iqm_percent": 100.0 * float(points[name][0]),
                "interval_percent": [100.0 * float(v) for v in intervals[name][:, 0]],
                "mean_percent": 100.0 * float(matrix.mean(axis=0).mean()),
            }
        )

    def key(row):
        return (-row["iqm_percent"], -row["mean_percent"])

    rows.sort(key=lambda row: (*key(row), row["policy"], row["file"]))
    for row, rank in zip(rows, _competition_ranks([key(row) for row in rows]), strict=True):
        row["rank"] = rank
    return rows, len(union)


# --------------------------------------------------------------------------------------------
# Markdown


def _cell(text: Any) -> str:
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _percent(value: float) -> str:
    return f"{value:.1f}"


def _interval_cell(point: float, interval: Sequence[float]) -> str:
    return f"{_percent(point)} [{_percent(interval[0])}, {_percent(interval[1])}]"


def _check_objectives(records: Sequence[tuple[str, Mapping[str, Any]]]) -> dict[str, str]:
    objectives: dict[str, tuple[str, str]] = {}
    for name, record in records:
        for i, env in enumerate(record["environments"]):
            first = objectives.setdefault(env["env_id"], (env["objective"], name))
            if first[0] != env["objective"]:
                raise LeaderboardError(
                    f"{name}: environments[{i}].objective: {env['objective']!r}, while {first[1]} "
                    f"has {first[0]!r} for {env['env_id']} (residuals would not compare)"
                )
    return {env_id: objective for env_id, (objective, _) in objectives.items()}


def render(
    records: Sequence[tuple[str, Mapping[str, Any]]],
    *,
    protocol: str = DEFAULT_PROTOCOL,
    split: str = "test",
    reps: int = DEFAULT_BOOTSTRAP_REPS,
    seed: int = BOOTSTRAP_SEED,
) -> str:
    """The leaderboard of ``records`` ((file name, validated record) pairs, all of ``protocol``)
    on ``split``, as Markdown. Raises :class:`LeaderboardError` when none is of that split."""
    chosen = [(name, r) for name, r in records if r["split"] == split]
    others = len(records) - len(chosen)
    if not chosen:
        raise LeaderboardError(
            f"no records of split {split!r} among the {len(records)} given (see --split)"
        )
    objectives = _check_objectives(chosen)
    env_ids = sorted(objectives, key=_env_key)
    lines = [
        f"# spacegc-envs leaderboard: protocol {protocol}, {split} split",
        "",
        f"{len(chosen)} record(s) of protocol {protocol} on the {split} split"
        + (f" ({others} record(s) of the other split left out)" if others else "")
        + ". x: converged in full state (position within c_r and velocity within c_v at the "
        "event). Brackets: 95 % Wilson score intervals over the kind's episodes.",
        "",
        "Within an environment, records rank by x-convergence averaged over the five kinds, a "
        f"kind a record lacks counting as 0 (shown as {MISSING}). Ties go to the smaller nominal "
        "optimality residual (a negative one, better than the reference optimum, ranks first; "
        "none ranks last). The optimality residual is "
        "the mean over the nominal episodes converged in full state: time objective "
        "100 (t_f - t_ref) / t_ref, mass objective 100 (m_ref - m_f) / m_ref. Rows ranked "
        f"{REFERENCE_RANK!r} are reference-optimum entries (control mode reference: the stored "
        "optimal trajectory, nothing flown), shown for comparison and left out of the ranking "
        "and of the aggregate.",
        "",
    ]
    aggregate, union = aggregate_rows(chosen, reps=reps, seed=seed)
    lines += ["## Aggregate over environments", ""]
    if not aggregate:
        lines.append("No record has flown episodes to aggregate.")
    else:
        lines += [
            "Task score: a record's x-convergence fraction on one (environment, kind); aggregate: "
            "the interquartile mean (IQM) of its task scores, with rliable's 95 % stratified "
            f"percentile bootstrap interval (episodes resampled within each task; {reps} "
            f"resamples, seed {seed}). Mean: the plain mean of the task scores. Every record is "
            f"aggregated over the {union} tasks of all records, a task it lacks scoring 0; "
            "ties in the IQM go to the higher mean.",
            "",
            "| Rank | Policy | Record | Tasks | IQM x [%] | Mean x [%] |",
            "|---:|---|---|---:|---|---:|",
        ]
    for row in aggregate:
        lines.append(
            f"| {row['rank']} | {_cell(row['policy'])} | {_cell(row['file'])} | "
            f"{row['tasks']}/{union} | {_interval_cell(row['iqm_percent'], row['interval_percent'])} "
            f"| {_percent(row['mean_percent'])} |"
        )
    for env_id in env_ids:
        lines += [
            "",
            f"## {env_id} ({objectives[env_id]} objective)",
            "",
            "| Rank | Policy | Record | Samples | "
            + " | ".join(f"{kind} x [%]" for kind in EVALUATION_KINDS)
            + " | Mean x [%] | Optimality residual, nominal [%] |",
            "|---:|---|---|---:|" + "---|" * len(EVALUATION_KINDS) + "---:|---:|",
        ]
        for row in environment_rows(chosen, env_id):
            cells = []
            for kind in EVALUATION_KINDS:
                s = row["summary"].get(kind)
                cells.append(
                    MISSING
                    if s is None
                    else _interval_cell(s["converged_percent"], s["converged_interval_percent"])
                )
            residual = row["residual_percent"]
            lines.append(
                f"| {row['rank']} | {_cell(row['policy'])} | {_cell(row['file'])} | "
                f"{row['samples']} | "
                + " | ".join(cells)
                + f" | {_percent(row['mean_x_percent'])} | "
                + (MISSING if residual is None else f"{residual:.3f}")
                + " |"
            )
    lines += [
        "",
        "## Records",
        "",
        "| Record | Policy | Type | sha256 | Suite | Commit | Created (UTC) | Backend |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, record in chosen:
        policy, suite = record["policy"], record["suite"]
        lines.append(
            f"| {_cell(name)} | {_cell(policy['name'])} | {_cell(policy['type'])} | "
            f"{(policy['sha256'] or MISSING)[:12]} | {_cell(suite['version'])} | "
            f"{(suite['git_commit'] or MISSING)[:12]} | {_cell(record['created_utc'])} | "
            f"{record['backend']} × {record['processes']} |"
        )
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# Command line


_reps = int_at_least(100, "number of resamples")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", metavar="DIR", help="folder of records: DIR/*.json")
    parser.add_argument(
        "--output",
        "-o",
        metavar="FILE.md",
        default=None,
        help="write the Markdown here, atomically (default: standard output)",
    )
    parser.add_argument(
        "--protocol",
        default=DEFAULT_PROTOCOL,
        help=f"protocol version to rank; a record of another is an error (default {DEFAULT_PROTOCOL})",
    )
    parser.add_argument(
        "--split", default="test", choices=SPLITS, help="split to rank (default test)"
    )
    parser.add_argument(
        "--bootstrap-reps",
        type=_reps,
        default=DEFAULT_BOOTSTRAP_REPS,
        metavar="N",
        help=f"bootstrap resamples of the aggregate's interval (default {DEFAULT_BOOTSTRAP_REPS})",
    )


def run(args: argparse.Namespace) -> int:
    try:
        records = load_records(args.directory, protocol=args.protocol)
        text = render(
            records,
            protocol=args.protocol,
            split=args.split,
            reps=getattr(args, "bootstrap_reps", DEFAULT_BOOTSTRAP_REPS),
        )
        if args.output:
            atomic_write_text(args.output, text)
        else:
            sys.stdout.write(text)
    except (RecordError, LeaderboardError, OSError) as error:
        if isinstance(error, OSError) and error.filename is not None and error.strerror:
            message = f"{error.filename}: {error.strerror}"
        else:
            message = str(error)
        print(f"{PROG}: error: {' '.join(message.split())}", file=sys.stderr)
        return EXIT_ERROR
    return 0
