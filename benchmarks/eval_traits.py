"""Trait-extraction accuracy on synthetic trees: trunk diameter, branch count and height MAEs.

Trees come from ``datr_tools.synth.generate_tree`` with seeds no test uses (default 7000+).
Each tree is turned into clouds under several conditions, each is run through
``datr_tools.traits.extract_traits`` with the default configuration (up axis found, not
declared), and the extracted traits are compared with the ground truth:

- ``complete``: points sampled uniformly on the ground-truth mesh;
- ``single_side``: the surface one camera sees from 2 m (open3d ray casting, no noise);
- robustness variants (``--variants all``): a coarser re-tessellation of the same skeleton
  (``remesh``), denser and sparser sampling (``dense``, ``sparse``), 2 mm Gaussian noise
  (``noisy``), the single side with 2 mm noise (``side_2mm``), and the single side seen from
  2.5 m with 3 mm noise (``side_noisy``).

No camera view comes with any of these clouds: the points alone are measured, as for a laser
scan or another project's reconstruction. Where the primaries a one-sided cloud hides are
estimated (:mod:`datr_tools.traits.hidden`), ``branches`` is that estimate, ``branches_seen`` the
count measured and ``branches_sd`` its standard deviation; the summary gives the MAE of both,
the measured count's share of the truth (and its tree-to-tree sd: what ``HiddenBranchConfig`` is
set from) and how often the truth lies within 2 sd.

``--seed-skeletons`` evaluates instead the five real AppleQSM seed skeletons (raw: leaning
trunks, zig-zag branches, branches at the measuring height) meshed by the cylinder-frustum QSM
mesher of ``datr_tools.export`` with 16 sides (``--mesher qsm``) or by the data engine's tube
mesher (``--mesher tube``), under the same conditions; ``--azimuths`` sees each single side from
each of those azimuths instead of one drawn at random.

Run ``python benchmarks/eval_traits.py --trees 10`` (add ``--variants all`` for every condition);
the one-sided seed trees without a camera:
``python benchmarks/eval_traits.py --seed-skeletons --mesher tube --variants single_side,side_2mm,complete
--azimuths 0,45,90,135,180,225,270,315``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from datr_tools.evaluate.metrics import error_statistics
from datr_tools.skeleton.mesh import tube_mesh
from datr_tools.synth.generator import TreeConfig, generate_tree
from datr_tools.traits.extract import ExtractionConfig, extract_traits

MAIN_VARIANTS = ("complete", "single_side")
ALL_VARIANTS = MAIN_VARIANTS + ("remesh", "dense", "sparse", "noisy", "side_2mm", "side_noisy")
SIDE_VARIANTS = ("single_side", "side_2mm", "side_noisy")
TARGETS = {"complete": (0.09, 1.47), "single_side": (0.3, 3.0)}


def complete_cloud(mesh, n_points: int, seed: int) -> np.ndarray:
    """Points sampled uniformly (by area) on a mesh surface, shape (n_points, 3)."""
    import trimesh

    return np.asarray(trimesh.sample.sample_surface(mesh, n_points, seed=seed)[0])


def single_side_cloud(
    mesh,
    *,
    distance_m: float = 2.0,
    azimuth_deg: float = 0.0,
    camera_height_m: float = 1.2,
    width_px: int = 900,
    height_px: int = 1440,
    vfov_deg: float = 90.0,
) -> np.ndarray:
    """The surface points one pinhole camera sees (first ray hits), shape (K, 3).

    The camera stands ``distance_m`` from the trunk axis at ``azimuth_deg``, at
    ``camera_height_m``, looking horizontally at the trunk; the field of view takes the whole tree.
    """
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
        o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)),
    )
    azimuth = np.radians(azimuth_deg)
    eye = [distance_m * np.cos(azimuth), distance_m * np.sin(azimuth), camera_height_m]
    rays = scene.create_rays_pinhole(
        fov_deg=vfov_deg,
        center=[0.0, 0.0, camera_height_m],
        eye=eye,
        up=[0.0, 0.0, 1.0],
        width_px=width_px,
        height_px=height_px,
    )
    hits = scene.cast_rays(rays)
    t = hits["t_hit"].numpy()
    r = rays.numpy()
    seen = np.isfinite(t)
    return r[seen][:, :3] + r[seen][:, 3:] * t[seen][:, None]


def variant_cloud(
    tree, variant: str, *, n_points: int, rng: np.random.Generator, azimuth_deg: float | None = None
) -> np.ndarray:
    """The cloud of one condition (module docstring); a single side from ``azimuth_deg``, or from
    one drawn from ``rng`` when it is None."""
    seed = int(rng.integers(2**31))

    def azimuth() -> float:  # drawn only for the single sides: the other conditions keep their draws
        return rng.uniform(0, 360) if azimuth_deg is None else azimuth_deg

    if variant == "complete":
        return complete_cloud(tree.mesh, n_points, seed)
    if variant == "single_side":
        return single_side_cloud(tree.mesh, azimuth_deg=azimuth())
    if variant == "side_2mm":
        side = single_side_cloud(tree.mesh, azimuth_deg=azimuth())
        return side + rng.normal(0, 0.002, side.shape)
    if variant == "remesh":
        coarse = tube_mesh(tree.skeleton, trunk_sides=16, branch_sides=7, twig_sides=5, dome_rings=1)
        return complete_cloud(coarse, n_points, seed)
    if variant == "dense":
        return complete_cloud(tree.mesh, 4 * n_points, seed)
    if variant == "sparse":
        return complete_cloud(tree.mesh, n_points // 4, seed)
    if variant == "noisy":
        return complete_cloud(tree.mesh, n_points, seed) + rng.normal(0, 0.002, (n_points, 3))
    if variant == "side_noisy":
        side = single_side_cloud(tree.mesh, distance_m=2.5, azimuth_deg=azimuth())
        return side + rng.normal(0, 0.003, side.shape)
    raise ValueError(f"unknown variant {variant!r}")


def _evaluate_tree(tree, seed: int, variants, n_points: int, config: ExtractionConfig, azimuths=None) -> list[dict]:
    rows = []
    for variant in variants:
        seen_from = azimuths if azimuths and variant in SIDE_VARIANTS else [None]
        for azimuth in seen_from:
            rng = np.random.default_rng([seed, len(variant)] + ([] if azimuth is None else [int(azimuth)]))
            points = variant_cloud(tree, variant, n_points=n_points, rng=rng, azimuth_deg=azimuth)
            rows.append(_measure(tree, seed, variant, azimuth, points, config))
    return rows


def _measure(tree, seed: int, variant: str, azimuth, points: np.ndarray, config: ExtractionConfig) -> dict:
    """One cloud through ``extract_traits``: the row of truth and estimates."""
    truth = tree.traits
    start = time.perf_counter()
    try:
        found = extract_traits(points, config=config).traits
        estimate = (found.trunk_diameter_cm, found.branch_count, found.tree_height_m)
        assert found.quality is not None
        interpolated = found.quality.trunk_interpolated
        whole = found.whole  # set where the primaries a one-sided cloud hides were estimated
        seen_count = whole.branch_count_seen if whole else found.branch_count
        count_sd = whole.branch_count_sd if whole else np.nan
    except Exception as error:  # report a failed tree, keep evaluating the others
        print(f"tree {seed} {variant}: extraction failed: {error}", file=sys.stderr)
        estimate, interpolated, seen_count, count_sd = (np.nan, np.nan, np.nan), False, np.nan, np.nan
    row = {
        "seed": seed,
        "mode": tree.mode,
        "variant": variant,
        "azimuth_deg": np.nan if azimuth is None else azimuth,
        "points": len(points),
        "trunk_true_cm": truth.trunk_diameter_cm,
        "trunk_cm": estimate[0],
        "trunk_interpolated": interpolated,
        "branches_true": truth.branch_count,
        "branches": estimate[1],
        "branches_seen": seen_count,
        "branches_sd": count_sd,
        "height_true_m": truth.tree_height_m,
        "height_m": estimate[2],
        "seconds": time.perf_counter() - start,
    }
    seen = "" if azimuth is None else f" az {azimuth:5.1f}"
    print(
        f"tree {seed} ({tree.mode}) {variant:12s}{seen} {len(points):7d} pts  trunk {truth.trunk_diameter_cm:5.2f} -> "
        f"{estimate[0]:5.2f} cm{' (interpolated)' if interpolated else ''}  branches {truth.branch_count:3d} -> "
        f"{estimate[1]:3.0f}  height {truth.tree_height_m:4.2f} -> {estimate[2]:4.2f} m  {row['seconds']:.1f} s",
        flush=True,
    )
    return row


def evaluate(
    n_trees: int, *, seed_start: int, variants, n_points: int, config: ExtractionConfig, tree_config: TreeConfig
) -> pd.DataFrame:
    """One row per (tree, variant): ground truth, estimates, errors and seconds."""
    rows = []
    for k in range(n_trees):
        rows += _evaluate_tree(generate_tree(seed_start + k, tree_config), seed_start + k, variants, n_points, config)
    return pd.DataFrame(rows)


def evaluate_seed_skeletons(
    *, variants, n_points: int, config: ExtractionConfig, sides: int = 16, mesher: str = "qsm", azimuths=None
) -> pd.DataFrame:
    """:func:`evaluate` on the real seed skeletons, meshed as cylinder frustums (``mesher="qsm"``,
    ``sides`` per ring) or as the data engine's tubes (``"tube"``); single sides seen from each of
    ``azimuths`` (degrees) when given."""
    from types import SimpleNamespace

    from datr_tools.export.qsm import qsm_mesh
    from datr_tools.synth.seeds import load_seed_skeleton, seed_paths
    from datr_tools.traits.definitions import traits_from_skeleton

    rows = []
    for k, path in enumerate(seed_paths()):
        skeleton = load_seed_skeleton(path)
        tree = SimpleNamespace(
            skeleton=skeleton,
            mesh=tube_mesh(skeleton) if mesher == "tube" else qsm_mesh(skeleton, sides=sides),
            traits=traits_from_skeleton(skeleton),
            mode=path.stem,
        )
        rows += _evaluate_tree(tree, k, variants, n_points, config, azimuths)
    return pd.DataFrame(rows)


def summarise(results: pd.DataFrame) -> pd.DataFrame:
    """MAE, worst tree (and MAPE, 75th percentile) per variant for trunk diameter, branch count and height."""
    rows = []
    for variant, group in results.groupby("variant", sort=False):
        trunk = error_statistics(group["trunk_cm"], group["trunk_true_cm"])
        branches = error_statistics(group["branches"], group["branches_true"])
        height = error_statistics(group["height_m"], group["height_true_m"])
        target = TARGETS.get(variant, (np.nan, np.nan))
        rows.append(
            {
                "variant": variant,
                "trees": trunk["n"],
                "failed": trunk["n_failed"],
                "trunk_mae_cm": trunk["mae"],
                "trunk_worst_cm": trunk["mae_max"],
                "trunk_mape_pct": trunk["mape_pct"],
                "trunk_p75_cm": trunk["mae_p75"],
                "trunk_target_cm": target[0],
                "branch_mae": branches["mae"],
                "branch_worst": branches["mae_max"],
                "branch_mape_pct": branches["mape_pct"],
                "branch_p75": branches["mae_p75"],
                "branch_target": target[1],
                "branch_bias": float(np.nanmean(group["branches"] - group["branches_true"])),
                "branch_seen_mae": float(np.nanmean(np.abs(group["branches_seen"] - group["branches_true"]))),
                "branch_seen_share": float(group["branches_seen"].sum() / group["branches_true"].sum()),
                "branch_seen_share_sd": float(np.nanstd(group["branches_seen"] / group["branches_true"])),
                "branch_within_2sd": float(
                    np.mean(np.abs(group["branches"] - group["branches_true"]) <= 2 * group["branches_sd"])
                )
                if group["branches_sd"].notna().any()
                else np.nan,
                "trunk_interpolated": int(group["trunk_interpolated"].sum()),
                "height_mae_m": height["mae"],
                "height_worst_m": height["mae_max"],
                "mean_seconds": float(group["seconds"].mean()),
            }
        )
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trees", type=int, default=10)
    parser.add_argument("--seed-start", type=int, default=7000, help="first tree seed (tests use seeds below 100)")
    parser.add_argument("--points", type=int, default=100_000, help="points of the complete clouds")
    parser.add_argument(
        "--variants", default=",".join(MAIN_VARIANTS), help=f"comma list, or 'all' ({', '.join(ALL_VARIANTS)})"
    )
    parser.add_argument("--mode", default="mixed", help="TreeConfig.mode of the synthetic trees")
    parser.add_argument(
        "--seed-skeletons",
        action="store_true",
        help="the five real seed skeletons, meshed as 16-sided cylinder frustums",
    )
    parser.add_argument(
        "--mesher", choices=("qsm", "tube"), default="qsm", help="mesher of the seed skeletons (--seed-skeletons)"
    )
    parser.add_argument(
        "--azimuths", help="comma list of degrees: every single side is seen from each (default: one at random)"
    )
    parser.add_argument("--csv", type=Path, help="also write the per-tree results here")
    args = parser.parse_args(argv)
    variants = ALL_VARIANTS if args.variants == "all" else tuple(v.strip() for v in args.variants.split(","))
    azimuths = [float(a) for a in args.azimuths.split(",")] if args.azimuths else None
    if args.seed_skeletons:
        results = evaluate_seed_skeletons(
            variants=variants, n_points=args.points, config=ExtractionConfig(), mesher=args.mesher, azimuths=azimuths
        )
    else:
        results = evaluate(
            args.trees,
            seed_start=args.seed_start,
            variants=variants,
            n_points=args.points,
            config=ExtractionConfig(),
            tree_config=TreeConfig(mode=args.mode),
        )
    if args.csv:
        results.to_csv(args.csv, index=False)
    summary = summarise(results)
    with pd.option_context("display.width", 200, "display.max_columns", 30, "display.precision", 3):
        print(summary.to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
