"""``citymesh-seg compare``: every method on the same buildings, scored, with a report.

Variants: every registered method (``segment.available_methods``) with its
paper preset, and one more per value of a declared ``preset`` parameter (e.g.
kmeans++'s ``building``). Each runs on the same inputs with the same seed
through the batch machinery (``batch.run``, ``jobs`` workers, one pool): a
task reads its buildings once and every variant segments each of them
(``batch.Job.variants``); each building is scored by ``scoring.score`` against its own truth (semantic
surfaces, or ``truth_dir`` human segmentations). With ``k_from_truth`` a
method that takes K gets, per mesh, the number of segments of its first human
segmentation (the benchmark's "k given").

Written to ``out_dir``: ``report.md`` and ``report.csv`` (per variant the mean
and standard deviation of every metric, time per building and per 10 000
faces, buildings that failed), ``buildings.csv`` (every building's row), ``metrics.png`` (each metric
per variant, bars with the standard deviation), ``time.png`` (seconds against
faces per building, log-log), ``pictures.png`` (the first ``pictures``
buildings, each variant's segmentation coloured by segment and, below, by
class) and ``report.html`` (the tables and the pictures on one page, images
embedded: no network resource).
"""

from __future__ import annotations

import base64
import csv
import html
import math
import time
from pathlib import Path

import numpy as np

from .scoring import human_segmentations, score, summary

#: metrics of the report's table and plot, where the rows have them (lower is better but for accuracy / IoU)
METRICS = (
    "rand_index_error",
    "rand_index_error_area",
    "hamming",
    "cut_discrepancy",
    "gce",
    "lce",
    "accuracy",
    "voted_accuracy",
    "instance_rand_index_error",
    "split_surfaces",
    "merged_segments",
    "segments",
)


def variants(methods=None) -> list[tuple[str, str, dict]]:
    """``(label, method, params)`` of every method (or those named) and its presets."""
    from .segment import SEGMENTERS, available_methods
    from .segment.base import Choice

    names = list(available_methods()) if methods in (None, "all") else list(methods)
    out = []
    for name in names:
        if name not in SEGMENTERS:
            raise ValueError(f"unknown method {name!r}; the methods: {', '.join(available_methods())}")
        out.append((name, name, {}))
        preset = SEGMENTERS[name].parameters.get("preset")
        default = SEGMENTERS[name]().get_params().get("preset")
        if isinstance(preset, Choice):
            out += [(f"{name} ({p})", name, {"preset": p}) for p in preset.choices if p != default]
    return out


def _k_of(path, truth_dir):
    """Segments of the first human segmentation of ``path``'s mesh, or None."""
    if truth_dir is None:
        return None
    segs = human_segmentations(truth_dir, Path(path).name.split(".")[0])
    if not segs:
        return None
    from .io.segfile import read_seg

    return int(len(np.unique(read_seg(segs[0]))))


def run_compare(
    inputs,
    out_dir,
    *,
    methods=None,
    truth_dir=None,
    k_from_truth=False,
    jobs=None,
    seed=0,
    pictures=3,
    progress=None,
    reader_options=None,
):
    """Run every variant on ``inputs`` (files / folders), write the report (module
    docstring) and return ``{label: summary}``. Each building is read once and every
    variant segments it in the same task (one pool for the whole comparison, the
    ``variants`` of ``batch.Job``). ``progress(fraction, message)`` is called over the
    whole comparison (False cancels). ``reader_options``: the readers' options (``crs``,
    ``default_crs``, ``lod``, ...)."""
    from . import batch
    from .inputs import expand_paths_found
    from .segment import SEGMENTERS

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [p for p, _ in expand_paths_found(inputs)]
    todo = variants(methods)
    takes_k = {m: "n_segments" in SEGMENTERS[m]().get_params() for _, m, _ in todo}
    runs = tuple((label, m, p, bool(k_from_truth) and takes_k[m]) for label, m, p in todo)
    k_by_file = {}
    if k_from_truth:
        k_by_file = {f: k for f in files if (k := _k_of(f, truth_dir)) is not None}
    job = batch.Job(variants=runs, k_by_file=k_by_file, random_state=seed, reader_options=dict(reader_options or {}))
    rows = {label: [] for label, _, _ in todo}
    failed = dict.fromkeys(rows, 0)
    kept = {}
    t0 = time.perf_counter()
    for item in batch.iter_buildings(batch.run(files, job, jobs=jobs, progress=progress)):
        if isinstance(item, batch.Failure):
            label = next((v for v in rows if item.message.startswith(f"{v}: ")), None)
            for v in [label] if label else rows:  # a file that cannot be read fails every variant
                failed[v] += 1
            continue
        if not hasattr(item, "mesh"):
            continue
        label = item.derived(("variant",))
        row = {"variant": label, **score(item, truth_dir)}
        row["seconds"] = item.derived(("seconds",)) or float("nan")
        rows[label].append(row)
        if len(kept.setdefault(label, [])) < pictures:
            kept[label].append(item)
    wall = time.perf_counter() - t0
    summaries = {label: dict(_summary(r), failed=failed[label]) for label, r in rows.items()}
    every = [r for v in rows.values() for r in v]
    _write_tables(out_dir, every, summaries, wall, len(files))
    plots = _plots(out_dir, every, summaries)
    plots.append(_pictures(out_dir, kept))
    _write_html(out_dir, summaries, [p for p in plots if p])
    return summaries


def _summary(rows) -> dict:
    s = summary(rows)
    for key in METRICS + ("seconds",):
        vals = [float(r[key]) for r in rows if isinstance(r.get(key), (int, float)) and not math.isnan(float(r[key]))]
        if vals:
            s[f"{key}_std"] = float(np.std(vals))
    secs = sum(r["seconds"] for r in rows if not math.isnan(r["seconds"]))
    faces = sum(r["faces"] for r in rows)
    s["seconds_per_building"] = secs / len(rows) if rows else float("nan")
    s["seconds_per_10k_faces"] = secs / faces * 1e4 if faces else float("nan")
    return s


def _write_tables(out_dir: Path, rows, summaries, wall: float, n_files: int) -> None:
    keys = [k for k in ("variant", "building_id", "file", "faces", "segments", "seconds") if any(k in r for r in rows)]
    keys += sorted({k for r in rows for k, v in r.items() if k not in keys and not isinstance(v, dict)})
    with open(out_dir / "buildings.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    cols = _columns(summaries)
    with open(out_dir / "report.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["variant", *cols])
        for label, s in summaries.items():
            w.writerow([label, *(s.get(c, "") for c in cols)])
    lines = ["| variant | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for label, s in summaries.items():
        lines.append(f"| {label} | " + " | ".join(_fmt(s.get(c)) for c in cols) + " |")
    (out_dir / "report.md").write_text(
        "# Methods compared\n\nMean (and standard deviation, `_std`) over the buildings; "
        "times in seconds (segment + classify, per building). "
        f"{len(summaries)} variants on the buildings of {n_files} files, each building read once; "
        f"{wall:.0f} s of wall time in all.\n\n" + "\n".join(lines) + "\n",
        encoding="utf-8",
    )


def _columns(summaries) -> list[str]:
    have = set().union(*(s.keys() for s in summaries.values())) if summaries else set()
    cols = ["buildings"]
    for k in METRICS:
        cols += [c for c in (k, f"{k}_std") if c in have]
    return cols + ["seconds_per_building", "seconds_per_10k_faces", "failed"]


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _plt():
    from .errors import require

    matplotlib = require("matplotlib", "plot", "the comparison's plots")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plots(out_dir: Path, rows, summaries) -> list[Path]:
    plt = _plt()
    labels = list(summaries)
    shown = [k for k in METRICS if any(k in s for s in summaries.values())]
    out = []
    if shown:
        ncol = min(3, len(shown))
        nrow = math.ceil(len(shown) / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False)
        for ax, key in zip(axes.ravel(), shown):
            mean = [summaries[v].get(key, np.nan) for v in labels]
            std = [summaries[v].get(f"{key}_std", 0.0) for v in labels]
            ax.bar(range(len(labels)), mean, yerr=std, capsize=3, color="#4c72b0")
            ax.set_xticks(range(len(labels)), labels, rotation=35, ha="right", fontsize=8)
            ax.set_title(key, fontsize=9)
        for ax in axes.ravel()[len(shown) :]:
            ax.set_axis_off()
        fig.tight_layout()
        fig.savefig(out_dir / "metrics.png", dpi=110)
        plt.close(fig)
        out.append(out_dir / "metrics.png")
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for v in labels:
        pts = [(r["faces"], r["seconds"]) for r in rows if r["variant"] == v and r["seconds"] > 0]
        if pts:
            x, y = zip(*pts)
            ax.scatter(x, y, s=10, label=v)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("faces")
    ax.set_ylabel("seconds (segment + classify)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "time.png", dpi=110)
    plt.close(fig)
    out.append(out_dir / "time.png")
    return out


def _pictures(out_dir: Path, kept) -> Path | None:
    """Each variant's first buildings side by side: by segment (row 1), by class (row 2)."""
    from matplotlib import colormaps
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .classes import CLASS_COLORS, OTHER_COLOR

    plt = _plt()
    labels = [v for v in kept if kept[v]]
    if not labels:
        return None
    n_b = max(len(kept[v]) for v in labels)
    fig = plt.figure(figsize=(3.2 * len(labels), 2.8 * 2 * n_b))
    tab = colormaps["tab20"]
    for b in range(n_b):
        for c, v in enumerate(labels):
            if b >= len(kept[v]):
                continue
            seg = kept[v][b]
            tri = seg.mesh.vertices[seg.mesh.faces]
            by_seg = [tab(int(s) % 20) for s in seg.labels]
            by_cls = [CLASS_COLORS.get(str(k), OTHER_COLOR) for k in seg.classes]
            for r, colors in enumerate((by_seg, by_cls)):
                ax = fig.add_subplot(2 * n_b, len(labels), (2 * b + r) * len(labels) + c + 1, projection="3d")
                ax.add_collection3d(Poly3DCollection(tri, facecolors=colors, edgecolors=(0, 0, 0, 0.1), linewidths=0.1))
                lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
                ax.set_xlim(lo[0], hi[0])
                ax.set_ylim(lo[1], hi[1])
                ax.set_zlim(lo[2], hi[2])
                ax.set_box_aspect(np.maximum(hi - lo, 1e-9))
                ax.set_axis_off()
                ax.set_title(f"{v}\n{seg.mesh.id[:24]} ({'segments' if r == 0 else 'classes'})", fontsize=7)
    fig.tight_layout()
    path = out_dir / "pictures.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _write_html(out_dir: Path, summaries, images) -> None:
    cols = _columns(summaries)
    head = "".join(f"<th>{html.escape(c)}</th>" for c in ["variant", *cols])
    body = "".join(
        "<tr><td>" + html.escape(v) + "</td>" + "".join(f"<td>{_fmt(s.get(c))}</td>" for c in cols) + "</tr>"
        for v, s in summaries.items()
    )
    imgs = "".join(
        f'<h2>{html.escape(p.stem)}</h2><img alt="{html.escape(p.stem)}" '
        f'src="data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}">'
        for p in images
    )
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>citymesh_seg: methods compared</title>"
        "<style>body{font-family:sans-serif}table{border-collapse:collapse}td,th{border:1px solid #ccc;"
        "padding:2px 6px;font-size:12px}img{max-width:100%}</style></head><body>"
        f"<h1>Methods compared</h1><table><tr>{head}</tr>{body}</table>{imgs}</body></html>"
    )
    (out_dir / "report.html").write_text(page, encoding="utf-8")


__all__ = ["run_compare", "variants", "METRICS"]
