"""Trait spreadsheets (MIAPPE-style): one row per tree, a long per-branch table, variables, run.

:func:`write_trait_tables` writes them to ``.xlsx`` (sheets ``trees``, ``branches``,
``variables``, ``run``) or to ``.csv`` (the tree table, ``<stem>_branches.csv`` beside it and
``<stem>_run.json`` with the variables and the run). Writing is atomic, and writing again into
an existing file updates the rows of the trees written (same ``tree_id``) and keeps the others.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from datr_tools import __version__
from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import atomic_path, file_lock, remove_stale_temp_files, write_json_atomic
from datr_tools.status import Status
from datr_tools.traits.definitions import BRANCH_VARIABLES, QUALITY_VARIABLES, TREE_VARIABLES, TreeTraits

METADATA_COLUMNS = (
    "tree_id",
    "status",
    "source_file",
    "date",
    "method",
    "scale_source",
    "scale_factor",
    "units_source",
)
TREE_TRAIT_COLUMNS = tuple(TREE_VARIABLES)
QUALITY_COLUMNS = tuple(QUALITY_VARIABLES)
BRANCH_COLUMNS = (
    "tree_id",
    "branch_id",
    "order",
    "parent_branch_id",
    "counted",
    "inferred",
    "length_cm",
    "basal_diameter_mm",
    "crotch_angle_deg",
    "height_cm",
    "basal_diameter_source",
)
METADATA_VARIABLES = {
    "tree_id": ("-", "Tree identifier (file stem unless given)."),
    "status": (
        "-",
        "ok; warn: <warnings> when the traits were measured but need a look (see warnings); or failed: <stage>: <reason> when the tree could not be processed (its traits are then empty).",
    ),
    "source_file": ("-", "The cloud, mesh or capture the traits were extracted from."),
    "date": ("ISO 8601", "Date of the capture, or of the run when the capture date is unknown."),
    "method": ("-", "How the traits were obtained (the extraction method, or ground_truth)."),
    "scale_source": (
        "-",
        "Where the metric scale came from: declared or stated file units, the metric sensor, or scale retrieval (s = H_ZED / H_rec).",
    ),
    "scale_factor": (
        "-",
        "Factor applied to the input coordinates (after unit conversion) to make them metric; 1 for metric inputs.",
    ),
    "units_source": ("-", "How the input's units were found (declared, or stated by the file)."),
    "branch_id": ("-", "Branch identifier within the tree's skeleton (0 is the trunk)."),
    "parent_branch_id": ("-", "Branch the branch leaves from (0 = the trunk)."),
    "counted": ("bool", "True for the primary branches counted in branch_count."),
    "basal_diameter_source": (
        "-",
        "How basal_diameter_mm was measured: silhouette (the camera's mask across the branch), extent (the branch's points across the view), skeleton (the skeleton's radii), capped (measured thicker than its parent: set to the parent's diameter).",
    ),
}


@dataclass(frozen=True)
class TreeRecord:
    """One tree's traits with the metadata of the tree table.

    Attributes
    ----------
    tree_id : str
    traits : TreeTraits
    status : Status or str
        ``ok``, ``warn: <warnings>``, or why the tree failed (``failed: <stage>: <reason>``).
    source_file : str
    date : str
        ISO date; today when empty.
    scale_source : str
    scale_factor : float
    units_source : str
    trait_methods : dict
        Per-trait method text for the variables sheet (e.g. the trunk fit's), else ``traits.method``.
    """

    tree_id: str
    traits: TreeTraits
    status: Status | str = "ok"
    source_file: str = ""
    date: str = ""
    scale_source: str = ""
    scale_factor: float = 1.0
    units_source: str = ""
    trait_methods: dict = field(default_factory=dict)

    @classmethod
    def failed(
        cls,
        tree_id: str,
        status: Status | str,
        *,
        source_file: str = "",
        method: str = "failed",
        date: str = "",
        scale_source: str = "",
        scale_factor: float = float("nan"),
    ) -> TreeRecord:
        """The row of a tree that could not be measured: NaN traits, and why in ``status``."""
        nan = float("nan")
        return cls(
            tree_id,
            TreeTraits(nan, nan, nan, (), method=method),
            status=status,
            source_file=source_file,
            date=date,
            scale_source=scale_source,
            scale_factor=scale_factor,
        )

    def tree_row(self) -> dict:
        summary = self.traits.summary()
        row = {
            "tree_id": str(self.tree_id),
            "status": str(self.status),
            "source_file": str(self.source_file),
            "date": self.date or _dt.date.today().isoformat(),
            "method": summary.pop("method"),
            "scale_source": self.scale_source,
            "scale_factor": float(self.scale_factor),
            "units_source": self.units_source,
        }
        row.update({name: summary[name] for name in TREE_TRAIT_COLUMNS})
        row.update({name: summary.get(name, "") for name in QUALITY_COLUMNS})
        return row

    def branch_rows(self) -> list[dict]:
        return [
            {"tree_id": str(self.tree_id), **{name: getattr(branch, name) for name in BRANCH_COLUMNS[1:]}}
            for branch in self.traits.branches
        ]


CSV_FLOAT_FORMAT = "%.10g"
"""Numbers in the CSV tables: 10 significant digits (the spreadsheet keeps full precision)."""


def _variables(records: Sequence[TreeRecord], old: pd.DataFrame | None = None) -> pd.DataFrame:
    """The variables sheet; each trait's methods are those of the trees written and those already listed."""
    listed = {}
    if old is not None and {"variable", "method"} <= set(old.columns):
        for name, method in zip(old["variable"], old["method"].fillna(""), strict=True):
            listed[name] = {m for m in str(method).split("; ") if m}

    def methods(name: str) -> str:
        return "; ".join(
            sorted(listed.get(name, set()) | {r.trait_methods.get(name, r.traits.method) for r in records})
        )

    rows = [
        {"variable": name, "table": "trees", "unit": unit, "definition": text, "method": ""}
        for name, (unit, text) in METADATA_VARIABLES.items()
        if name in METADATA_COLUMNS
    ]
    rows += [
        {"variable": name, "table": "trees", "unit": unit, "definition": text, "method": methods(name)}
        for name, (unit, text) in TREE_VARIABLES.items()
    ]
    rows += [
        {"variable": name, "table": "trees", "unit": unit, "definition": text, "method": ""}
        for name, (unit, text) in QUALITY_VARIABLES.items()
    ]
    rows += [
        {"variable": name, "table": "branches", "unit": unit, "definition": text, "method": ""}
        for name, (unit, text) in METADATA_VARIABLES.items()
        if name in BRANCH_COLUMNS
    ]
    rows += [
        {"variable": name, "table": "branches", "unit": unit, "definition": text, "method": methods(name)}
        for name, (unit, text) in BRANCH_VARIABLES.items()
    ]
    return pd.DataFrame(rows, columns=["variable", "table", "unit", "definition", "method"])


def _run_rows(config: dict | None, extra: dict | None) -> pd.DataFrame:
    rows = {
        "toolkit": "datr_tools",
        "toolkit_version": __version__,
        "written": _dt.datetime.now().isoformat(timespec="seconds"),
        "python": platform.python_version(),
        **(extra or {}),
        "configuration": json.dumps(config or {}, sort_keys=True, default=str),
    }
    return pd.DataFrame({"key": list(rows), "value": [str(v) for v in rows.values()]})


def _merge(old: pd.DataFrame | None, new: pd.DataFrame, tree_ids: list[str]) -> pd.DataFrame:
    """The old rows of other trees with the new rows in place of those of ``tree_ids`` (file order kept)."""
    if old is None or old.empty:
        return new.reset_index(drop=True)
    old = old.assign(tree_id=old["tree_id"].astype(str))
    old_ids = list(dict.fromkeys(old["tree_id"]))
    rank = {tree_id: k for k, tree_id in enumerate(old_ids + [t for t in tree_ids if t not in old_ids])}
    kept = old[~old["tree_id"].isin(tree_ids)]
    merged = (
        pd.concat([frame for frame in (kept, new) if not frame.empty], ignore_index=True)
        if not (kept.empty and new.empty)
        else new
    )
    merged = merged.iloc[merged["tree_id"].map(rank).argsort(kind="stable")]
    columns = list(new.columns) + [c for c in merged.columns if c not in new.columns]
    return merged[columns].reset_index(drop=True)


def branch_table_path(path: str | Path) -> Path:
    """Where the branch table of a CSV tree table goes: ``<stem>_branches.csv``."""
    path = Path(path)
    return path.with_name(f"{path.stem}_branches.csv")


def read_trait_tables(path: str | Path) -> dict[str, pd.DataFrame]:
    """The tables of a trait spreadsheet: ``trees``, ``branches``, ``variables`` (and ``run`` for xlsx)."""
    path = Path(path)
    if not path.exists():
        raise DatrInputError("trait table not found", path)
    try:
        if path.suffix.lower() == ".xlsx":
            return pd.read_excel(path, sheet_name=None, dtype={"tree_id": str})
        tables = {"trees": pd.read_csv(path, dtype={"tree_id": str})}
        branches = branch_table_path(path)
        tables["branches"] = (
            pd.read_csv(branches, dtype={"tree_id": str}) if branches.exists() else pd.DataFrame(columns=BRANCH_COLUMNS)
        )
        run = path.with_name(f"{path.stem}_run.json")
        if run.exists():
            tables["variables"] = pd.DataFrame(json.loads(run.read_text()).get("variables", []))
        return tables
    except (ValueError, OSError, KeyError, json.JSONDecodeError) as error:
        raise DatrInputError(f"cannot read trait table ({error})", path) from None


def write_trait_tables(
    records: Sequence[TreeRecord], path: str | Path, *, config: dict | None = None, run_info: dict | None = None
) -> dict[str, Path]:
    """Write (or update) a trait spreadsheet.

    Parameters
    ----------
    records : sequence of TreeRecord
        The trees to write; rows of other trees already in ``path`` are kept.
    path : str or Path
        ``.xlsx`` (four sheets) or ``.csv`` (tree table; branches and run beside it).
    config : dict, optional
        The configuration used (e.g. ``ExtractionConfig.to_dict()``), saved in the run sheet.
    run_info : dict, optional
        More key/value pairs for the run sheet (command line, inputs...).

    Returns
    -------
    dict
        Paths written (``trees``; ``branches`` and ``run`` for CSV).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".xlsx", ".csv"):
        raise DatrInputError("trait tables are written as .xlsx or .csv", path)
    if not records:
        raise DatrInputError("no trees to write", path)
    ids = [str(r.tree_id) for r in records]
    if len(set(ids)) != len(ids):
        raise DatrInputError(
            f"tree_id repeated among the trees written: {sorted({i for i in ids if ids.count(i) > 1})}", path
        )
    trees = pd.DataFrame(
        [r.tree_row() for r in records], columns=list(METADATA_COLUMNS + TREE_TRAIT_COLUMNS + QUALITY_COLUMNS)
    )
    branches = pd.DataFrame([row for r in records for row in r.branch_rows()], columns=list(BRANCH_COLUMNS))
    # read, merge and write under one lock: two runs writing into one table never lose a row
    with file_lock(path):
        for written_path in _written_files(path, suffix):
            remove_stale_temp_files(written_path)  # of a writer that was killed (only the lock holder writes them)
        return _merge_and_write(path, suffix, trees, branches, ids, records, config, run_info)


def _written_files(path: Path, suffix: str) -> tuple[Path, ...]:
    """The files a write of the table ``path`` replaces. A workbook is one file; a CSV table also
    writes its branch table and run record. The workbook's lock does not cover a CSV table's
    files beside it (traits.xlsx and traits.csv share the stem), so the two lists must stay apart."""
    if suffix == ".xlsx":
        return (path,)
    return (path, branch_table_path(path), path.with_name(f"{path.stem}_run.json"))


def _merge_and_write(
    path: Path,
    suffix: str,
    trees: pd.DataFrame,
    branches: pd.DataFrame,
    ids: list[str],
    records: Sequence[TreeRecord],
    config: dict | None,
    run_info: dict | None,
) -> dict[str, Path]:
    old = read_trait_tables(path) if path.exists() else {}
    trees = _merge(old.get("trees"), trees, ids)
    branches = _merge(old.get("branches"), branches, ids)
    variables = _variables(records, old.get("variables"))
    run = _run_rows(config, run_info)
    if suffix == ".xlsx":
        with atomic_path(path) as tmp, pd.ExcelWriter(tmp, engine="openpyxl") as writer:
            trees.to_excel(writer, sheet_name="trees", index=False)
            branches.to_excel(writer, sheet_name="branches", index=False)
            variables.to_excel(writer, sheet_name="variables", index=False)
            run.to_excel(writer, sheet_name="run", index=False)
        return {"trees": path}
    written = {"trees": path, "branches": branch_table_path(path), "run": path.with_name(f"{path.stem}_run.json")}
    with atomic_path(written["branches"]) as tmp:
        branches.to_csv(tmp, index=False, float_format=CSV_FLOAT_FORMAT)
    write_json_atomic(
        written["run"],
        {"run": dict(zip(run["key"], run["value"], strict=True)), "variables": variables.to_dict(orient="records")},
    )
    with atomic_path(path) as tmp:
        trees.to_csv(tmp, index=False, float_format=CSV_FLOAT_FORMAT)
    return written
