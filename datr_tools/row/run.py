"""Running a whole row: find its trees, run every tree as a ``dask.distributed`` task, write the
row's spreadsheet and picture.

Each tree's task is :func:`datr_tools.pipeline.run_trees` on its capture folder into the row's
output (so each tree gets exactly what ``datr run`` gives it: ``OUT/<tree_id>/``, its rows in
``OUT/traits.xlsx``/``.csv`` under the tables' lock, and its completion marker). A finished tree
(marker of the same capture and configuration) is never recomputed — not on a rerun, and not
when the scheduler re-sends the task of a lost worker. The row tables are rebuilt from the
per-tree tables after every finished tree.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import atomic_path, file_lock, write_json_atomic
from datr_tools.pipeline import COMPLETION_MARKER, PipelineConfig
from datr_tools.row.config import TRAJECTORY_METHODS, RowRunConfig
from datr_tools.row.find import CUT_AT_END, CUT_AT_START, FOUND, TreeFindingConfig, find_trees, write_tree_capture
from datr_tools.row.passes import open_row_pass
from datr_tools.status import Status

ROW_TABLES = ("row_traits.csv", "row_traits.xlsx")
ROW_PLOT = "row_plot.png"
FOUND_TREES = "found_trees.json"
ROW_LOG = "row_log.jsonl"
CAPTURES = "captures"


@dataclass(frozen=True)
class RowResult:
    """What a row run did.

    Attributes
    ----------
    trees : pandas.DataFrame
        The row table (one row per tree found, cut trees included), as in ``row_traits.csv``.
    computed : list of str
        Trees computed by this run (the others were kept from an earlier one, or cut).
    seconds : float
        Wall time of the whole run.
    dashboard : str
        The Dask dashboard's address ("" without one).
    """

    trees: pd.DataFrame
    computed: list[str]
    seconds: float
    dashboard: str


def tree_task(capture: str, out: str, config: dict) -> dict:
    """One tree on a worker: :func:`~datr_tools.pipeline.run_trees` on its capture folder into
    the row's output; a tree already finished there is kept, not recomputed. Returns its id,
    status, whether it was computed, its time and the worker."""
    import cv2
    import torch

    from datr_tools.config import cpu_threads
    from datr_tools.pipeline import run_trees

    # a worker keeps to its share of the cores (OMP_NUM_THREADS, which Dask's nanny sets to 1),
    # also in the libraries that do not read that variable themselves
    cv2.setNumThreads(cpu_threads())
    torch.set_num_threads(cpu_threads())
    start = time.perf_counter()
    (outcome,) = run_trees([capture], out, PipelineConfig.from_dict(config), progress=False, resume=True)
    computed = "kept" not in outcome.outputs
    record = {
        "tree_id": outcome.tree_id,
        "status": str(outcome.status),
        "computed": computed,
        "seconds": round(time.perf_counter() - start, 3),
        "worker_pid": os.getpid(),
    }
    if computed:
        log = Path(out) / ROW_LOG
        with file_lock(log), open(log, "a") as handle:
            handle.write(json.dumps({**record, "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}) + "\n")
    return record


def _client(scheduler: str | None, config: RowRunConfig):
    """A client of the cluster at ``scheduler``, or of a new local cluster (one thread and
    ``memory_per_worker_gb`` per worker process); the cluster to close (None for an address)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError) as error:
            raise DatrInputError(f"cannot reach the Dask scheduler at {scheduler} ({error})") from None
    cluster = LocalCluster(
        n_workers=config.workers,
        threads_per_worker=1,
        processes=True,
        memory_limit=f"{config.memory_per_worker_gb}GB",
        dashboard_address="127.0.0.1:0",
        silence_logs=40,
    )
    return Client(cluster), cluster


def find_row_trees(
    passes, out: Path, pipeline: PipelineConfig, config: RowRunConfig, *, corrections=None, progress=None
) -> list[dict]:
    """Open every pass, find its trees, write each found tree's capture into ``out/captures/``
    (with a user's ``corrections``: tree id to a :class:`~datr_tools.io.targets.TargetHint`, put
    in its ``target.json``) and the trees into ``out/found_trees.json``; returns them
    (``FoundTree.to_dict`` + pass, capture)."""
    trajectory = (
        config.trajectory_frames if config.trajectory_frames >= 0 else TRAJECTORY_METHODS.get(pipeline.method, 0)
    )
    found: list[dict] = []
    for path in passes:
        row_pass = open_row_pass(path)
        trees = find_trees(
            row_pass,
            trajectory_frames=trajectory,
            config=config.finding,
            progress=None if progress is None else (lambda index, p=row_pass: progress(p, index)),
        )
        if not trees:
            raise DatrInputError("no trunk found along the pass", row_pass.folder)
        for tree in trees:
            entry = {"pass": str(row_pass.folder), **tree.to_dict(), "capture": ""}
            if tree.status == FOUND:
                entry["capture"] = str(write_tree_capture(row_pass, tree, out / CAPTURES / tree.tree_id))
            found.append(entry)
    ids = [entry["tree_id"] for entry in found]
    if len(set(ids)) != len(ids):
        raise DatrInputError("two passes have the same name: their tree ids would collide; rename one folder")
    _apply_corrections(found, corrections or {})
    write_json_atomic(out / FOUND_TREES, {"trees": found})
    return found


def _apply_corrections(found: list[dict], corrections) -> None:
    """Write each corrected tree's click into its capture's ``target.json`` (its expected position kept)."""
    from dataclasses import replace

    from datr_tools.io.targets import read_target_hint, write_target_hint

    captures = {entry["tree_id"]: entry["capture"] for entry in found if entry["capture"]}
    unknown = sorted(set(corrections) - set(captures))
    if unknown:
        raise DatrInputError(
            f"--target-px names tree(s) {', '.join(unknown)} that the pass does not hold as measured trees "
            f"(found: {', '.join(captures) or 'none'})"
        )
    for tree_id, hint in corrections.items():
        folder = Path(captures[tree_id])
        earlier = read_target_hint(folder)
        write_target_hint(folder, replace(hint, expected_px=None if earlier is None else earlier.expected_px))


def _measure_on(client, measured: list[dict], found: list[dict], out: Path, pipeline, config, *, progress: bool):
    """Each found tree as a task on ``client``; the row tables are rewritten as each finishes.
    Returns the ids of the trees computed now (the others were finished by an earlier run)."""
    from dask.distributed import as_completed
    from tqdm.auto import tqdm

    computed: list[str] = []
    futures = [
        client.submit(
            tree_task, entry["capture"], str(out), pipeline.to_dict(), key=f"tree-{entry['tree_id']}", pure=False
        )
        for entry in measured
    ]
    with tqdm(total=len(futures), desc="trees", unit="tree", disable=not progress) as bar:
        for future in as_completed(futures):
            record = future.result()
            if record["computed"]:
                computed.append(record["tree_id"])
            bar.set_postfix_str(f"{record['tree_id']} {record['status'][:20]}")
            bar.update(1)
            write_row_tables(out, found, config.finding)
    return computed


def run_row(
    passes,
    out: str | Path,
    pipeline: PipelineConfig = PipelineConfig(),
    config: RowRunConfig = RowRunConfig(),
    *,
    corrections=None,
    scheduler: str | None = None,
    progress: bool = True,
    resume: bool = True,
    on_dashboard=None,
) -> RowResult:
    """Find the trees of every pass and run the pipeline on each as a Dask task.

    Parameters
    ----------
    passes : iterable of path
        Row pass folders (:mod:`datr_tools.row.passes`).
    out : path
        Output folder: ``row_traits.csv``/``.xlsx``, ``row_plot.png``, ``found_trees.json``,
        ``row_log.jsonl`` (every tree computed, on which worker), the per-tree outputs and
        tables of ``datr run`` (``<tree_id>/``, ``traits.xlsx``/``.csv``), ``captures/``.
    pipeline : PipelineConfig
        The pipeline run on every tree (masking runs on one thread per worker).
    config : RowRunConfig
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); a local cluster otherwise.
    progress : bool
        A progress bar over the trees.
    corrections : mapping of str to TargetHint, optional
        A user's clicks: tree id to its click on the target (and regions to drop) in its capture
        view; such a tree is measured again.
    resume : bool
        Keep trees finished by an earlier run into ``out`` (False: recompute every tree).
    on_dashboard : callable, optional
        Called with the dashboard's address once the cluster is up.
    """
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # an unreachable scheduler fails before any work; a local cluster starts once there is work
    client, cluster = _client(scheduler, config) if scheduler else (None, None)
    try:
        found = find_row_trees(passes, out, pipeline, config, corrections=corrections)
    except BaseException:
        if client is not None:
            client.close()
        raise
    write_json_atomic(out / "row_config.json", {"pipeline": pipeline.to_dict(), "row": config.to_dict()})
    if not resume:
        for entry in found:
            (out / entry["tree_id"] / COMPLETION_MARKER).unlink(missing_ok=True)
    measured = [entry for entry in found if entry["status"] == FOUND]
    if client is None:
        client, cluster = _client(None, config)
    dashboard = client.dashboard_link or ""
    if on_dashboard is not None:
        on_dashboard(dashboard)
    try:
        computed = _measure_on(client, measured, found, out, pipeline, config, progress=progress)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    trees = write_row_tables(out, found, config.finding, plot=True)
    return RowResult(trees, computed, time.perf_counter() - start, dashboard)


def trunk_offset_m(tree_folder: Path, found_xy_m) -> float:
    """Horizontal distance (m) between the trunk base a tree's reconstruction measured (the
    tree frame's origin, put in the world with ``reconstruction.json``'s transforms) and its
    trunk found along the row; NaN without a reconstruction."""
    try:
        saved = json.loads((tree_folder / "reconstruction.json").read_text())
        camera_to_tree, pose = np.array(saved["camera_to_tree"]), np.array(saved["camera_pose"])
    except (OSError, ValueError, KeyError, TypeError):
        return float("nan")
    base = pose @ np.linalg.solve(camera_to_tree, [0.0, 0.0, 0.0, 1.0])
    return float(np.hypot(*(base[:2] - np.asarray(found_xy_m, dtype=float))))


def _with_trunk_check(status: str, offset_m: float, finding: TreeFindingConfig) -> str:
    """``status`` with the warning ``trunk_mismatch`` when the measured trunk base stands more
    than ``finding.max_trunk_offset_m`` from the trunk found along the row."""
    if not (np.isfinite(offset_m) and offset_m > finding.max_trunk_offset_m):
        return status
    warning = (
        f"trunk_mismatch: the measured trunk base stands {offset_m:.2f} m from the trunk found along the row "
        "(the traits may be of a post or a neighbour)"
    )
    return str(Status.parse(status).warned(warning))


def row_table(
    out: Path, found: list[dict], per_tree: pd.DataFrame, finding: TreeFindingConfig = TreeFindingConfig()
) -> pd.DataFrame:
    """The row table: one row per tree found (cut ones too), its position and the columns of the
    per-tree table ``per_tree`` (the trees sheet of ``out/traits.csv``) — a tree not finished yet
    has status ``pending`` — and ``trunk_offset_m``, the measured trunk base's distance from the
    trunk found along the row (past ``finding.max_trunk_offset_m`` its status warns
    ``trunk_mismatch``)."""
    rows = []
    for entry in found:
        row = {
            "tree_id": entry["tree_id"],
            "position_m": entry["position_m"],
            "status": entry["status"] if entry["status"] != FOUND else PENDING,
            "position_sd_m": entry["position_sd_m"],
            "pass": entry["pass"],
            "capture_frame": entry["capture_frame"],
            "detections": entry["detections"],
        }
        match = per_tree[per_tree["tree_id"] == entry["tree_id"]] if len(per_tree) else per_tree
        if entry["status"] == FOUND and len(match):
            values = match.iloc[0].to_dict()
            finished = (out / entry["tree_id"] / COMPLETION_MARKER).exists()
            if finished or Status.parse(values["status"]).failed:
                row["status"] = values.pop("status")
                values.pop("tree_id")
                row.update(values)
            if finished:
                offset = trunk_offset_m(out / entry["tree_id"], entry["world_xy_m"])
                row["trunk_offset_m"] = offset
                row["status"] = _with_trunk_check(row["status"], offset, finding)
        rows.append(row)
    return pd.DataFrame(rows)


def row_summary(trees: pd.DataFrame) -> pd.DataFrame:
    """The row summary sheet: counts by status and, over the measured trees, mean, standard
    deviation, minimum and maximum of the key traits and of the trunk spacing."""
    states = trees["status"].map(row_state)
    measured = trees[states.isin(("ok", "warn"))]
    lines: list[tuple[str, float, str]] = [
        ("trees found", len(trees), "count"),
        ("measured: ok", int((states == "ok").sum()), "count"),
        ("measured: with warnings", int((states == "warn").sum()), "count"),
        ("failed", int((states == "failed").sum()), "count"),
        ("cut by the pass (not measured)", int((states == "cut").sum()), "count"),
        (
            "measured with trunk_mismatch (traits suspect)",
            int(trees["status"].astype(str).str.contains("trunk_mismatch").sum()),
            "count",
        ),
        ("pending", int((states == "pending").sum()), "count"),
    ]
    spacing = np.diff(np.sort(trees["position_m"].to_numpy(dtype=float)))
    columns = [("trunk_diameter_cm", "cm"), ("tree_height_m", "m"), ("branch_count", "count")]
    for column, unit in columns:
        values = pd.to_numeric(measured.get(column, pd.Series(dtype=float)), errors="coerce").dropna()
        for stat, value in (
            ("mean", values.mean()),
            ("sd", values.std()),
            ("min", values.min()),
            ("max", values.max()),
        ):
            lines.append((f"{column} {stat}", float(value) if len(values) else float("nan"), unit))
    lines += [
        ("trunk spacing mean", float(spacing.mean()) if len(spacing) else float("nan"), "m"),
        ("trunk spacing min", float(spacing.min()) if len(spacing) else float("nan"), "m"),
    ]
    return pd.DataFrame(lines, columns=["quantity", "value", "unit"])


def write_row_tables(
    out: Path, found: list[dict], finding: TreeFindingConfig = TreeFindingConfig(), *, plot: bool = False
) -> pd.DataFrame:
    """Write ``row_traits.csv`` and ``row_traits.xlsx`` (sheets ``trees``, ``summary``,
    ``branches``) atomically, and with ``plot`` the row picture; returns the row table."""
    from datr_tools.export import read_trait_tables
    from datr_tools.export.tables import CSV_FLOAT_FORMAT

    per_tree = read_trait_tables(out / "traits.csv") if (out / "traits.csv").exists() else {}
    trees = row_table(out, found, per_tree.get("trees", pd.DataFrame()), finding)
    summary = row_summary(trees)
    branches = per_tree.get("branches", pd.DataFrame())
    if len(branches):
        branches = branches[branches["tree_id"].isin(trees["tree_id"])]
    with file_lock(out / ROW_TABLES[0]):
        with atomic_path(out / ROW_TABLES[0]) as tmp:
            trees.to_csv(tmp, index=False, float_format=CSV_FLOAT_FORMAT)
        with atomic_path(out / ROW_TABLES[1]) as tmp, pd.ExcelWriter(tmp, engine="openpyxl") as writer:
            trees.to_excel(writer, sheet_name="trees", index=False)
            summary.to_excel(writer, sheet_name="summary", index=False)
            branches.to_excel(writer, sheet_name="branches", index=False)
    if plot:
        import matplotlib.pyplot as plt

        from datr_tools.export.figures import save_figure

        # written, then closed: row_figure is a pyplot figure (a notebook shows it inline), and a
        # long run of row tables would otherwise keep every one open
        plt.close(save_figure(row_figure(trees), out / ROW_PLOT))
    return trees


STATUS_COLOURS = {"ok": "tab:green", "warn": "tab:orange", "failed": "tab:red", "cut": "0.6", "pending": "0.8"}
# A row table's status is a tree's Status, or one of the row's own states: cut by the pass, not run yet.
PENDING = "pending"


def row_state(status: str) -> str:
    """``ok``, ``warn``, ``failed`` (a tree's :class:`~datr_tools.status.Status`), ``cut`` or ``pending``."""
    text = str(status)
    if text == PENDING:
        return PENDING
    if text in (CUT_AT_START, CUT_AT_END):
        return "cut"
    return Status.parse(text).level


def row_figure(trees: pd.DataFrame):
    """The row along its length: each trunk's position, and its trunk diameter (with its
    uncertainty), height and primary branch count, coloured by status.

    Examples
    --------
    Three trees of a row table (:attr:`RowResult.trees`): one ok, one whose height the frame
    cut (a warning), one the pass cut (not measured); the trunks coloured by status:

    >>> import matplotlib.pyplot as plt
    >>> import pandas as pd
    >>> from matplotlib.colors import to_hex
    >>> trees = pd.DataFrame(
    ...     {
    ...         "tree_id": ["row_t000", "row_t001", "row_t002"],
    ...         "position_m": [0.24, 1.33, 2.05],
    ...         "status": ["ok", "warn: height_truncated", "cut: end of the pass"],
    ...         "trunk_diameter_cm": [4.1, 3.6, None],
    ...         "trunk_diameter_uncertainty_cm": [0.2, 0.3, None],
    ...         "tree_height_m": [2.9, 2.4, None],
    ...         "branch_count": [24, 17, None],
    ...         "height_truncated": [False, True, None],
    ...     }
    ... )
    >>> figure = row_figure(trees)
    >>> figure.get_suptitle(), [axis.get_ylabel() for axis in figure.axes]
    ('3 trees along the row', ['trunks', 'trunk diameter (cm)', 'height (m)', 'primary branches'])
    >>> [to_hex(colour) for colour in figure.axes[0].collections[0].get_facecolors()]  # ok, warn, cut
    ['#2ca02c', '#ff7f0e', '#999999']
    >>> plt.close(figure)
    """
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(
        4, 1, figsize=(max(8.0, 0.45 * len(trees) + 4), 8.0), sharex=True, gridspec_kw={"height_ratios": [0.5, 1, 1, 1]}
    )
    positions = trees["position_m"].to_numpy(dtype=float)
    colours = np.array([STATUS_COLOURS[row_state(s)] for s in trees["status"]], dtype=object)
    axes[0].scatter(positions, np.zeros(len(trees)), c=list(colours), s=80, marker="|", linewidths=3)
    for x, tree_id in zip(positions, trees["tree_id"], strict=True):
        axes[0].annotate(
            str(tree_id).rsplit("_", 1)[-1], (x, 0), xytext=(0, 7), textcoords="offset points", ha="center", fontsize=7
        )
    axes[0].set_yticks([])
    axes[0].set_ylabel("trunks")
    truncated = (
        trees["height_truncated"].astype(str).str.lower().eq("true").to_numpy()
        if "height_truncated" in trees
        else np.zeros(len(trees), bool)
    )
    panels = [
        ("trunk_diameter_cm", "trunk diameter (cm)", "trunk_diameter_uncertainty_cm", False),
        ("tree_height_m", "height (m)", None, True),
        ("branch_count", "primary branches", None, True),
    ]
    for axis, (column, label, error, bounded) in zip(axes[1:], panels, strict=True):
        values = pd.to_numeric(trees.get(column, pd.Series(np.nan, index=trees.index)), errors="coerce").to_numpy()
        if error and error in trees:
            errors = pd.to_numeric(trees[error], errors="coerce").to_numpy()
            axis.errorbar(positions, values, yerr=errors, fmt="none", ecolor="0.5", capsize=2)
        lower = truncated if bounded else np.zeros(len(trees), bool)
        # a value the frame cut (height_truncated) is a lower bound: an upward triangle
        for marks, marker in ((~lower, "o"), (lower, "^")):
            if marks.any():
                axis.scatter(positions[marks], values[marks], c=list(colours[marks]), s=30, marker=marker, zorder=3)
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    axes[-1].set_xlabel("position along the row (m from the pass's start)")
    handles = [plt.Line2D([], [], marker="o", ls="", color=c, label=k) for k, c in STATUS_COLOURS.items()]
    handles.append(plt.Line2D([], [], marker="^", ls="", color="0.3", label="lower bound (cut by the frame)"))
    figure.legend(handles=handles, ncol=len(handles), loc="upper center", bbox_to_anchor=(0.5, 0.965), fontsize=8)
    figure.suptitle(f"{len(trees)} trees along the row", y=0.995)
    figure.tight_layout(rect=(0, 0, 1, 0.94))
    return figure
