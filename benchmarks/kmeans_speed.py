"""Speed of ``citymesh_seg.segment.kmeans.kmeans_pp`` against scikit-learn's KMeans.

Not a timed test: run it by hand and read the numbers::

    .venv/bin/python benchmarks/kmeans_speed.py [--level 8] [--repeats 3]

Features: the FZK-Haus (shared data, 16 triangles) with every triangle split
into 4 by its edge midpoints ``--level`` times (4^8 · 16 = 1,048,576 faces),
normalized as in §3.2.1 (``citymesh_seg.normalize``); the features are the
(m, 3) float64 normalized triangle centroids, exactly what ``KMeansPP`` feeds
to ``kmeans_pp``. Every original triangle gets the same number of small ones,
so small triangles are sampled more densely: 16 planar grids of points.

Three comparisons, K = 5, every timing the median of ``--repeats`` runs, the
runs of both implementations interleaved so background load hits both alike:

A. Same initial centres (D² seeding of ``seed_centers``, seeds 0..r-1), both
   running Lloyd until no label changes (sklearn ``tol=0``). This compares the
   iterations themselves: same iterates, so the inertia must agree. sklearn
   runs with its default OpenMP threads (one per CPU) and, as a second
   reference, limited to one thread like ``kmeans_pp`` (numpy, one core):
   on a machine shared with other processes a busy core slows sklearn's
   statically scheduled threads, so both figures are printed with wall and
   CPU seconds.
B. The whole fit with each one's own k-means++: ``kmeans_pp(seeding="d2")``
   vs ``KMeans(n_clusters=5, init="k-means++", n_init=1, algorithm="lloyd")``
   (sklearn's default ``tol=1e-4`` stops on a small centre shift, the paper's
   rule — and ``kmeans_pp``'s default — on no label change, so ``kmeans_pp``
   is also timed with ``tol=1e-4``), and the paper's D seeding. sklearn's
   k-means++ is the greedy variant (2 + log K candidates per step, the best
   kept), ours is the plain one, so the seeds and iteration counts differ.
C. Quality: best inertia over ``--seeds`` random states for each.

``n_iter``: sklearn counts the final pass that finds no change as an
iteration; ``kmeans_pp`` counts update steps, so on the same iterates
sklearn's number is ours + 1.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import citymesh_seg as cms  # noqa: E402
from citymesh_seg.segment.kmeans import kmeans_pp, seed_centers  # noqa: E402

SHARED = Path(os.environ.get("CITYMESH_SHARED", ROOT.parent / "shared"))
FZK = SHARED / "data/citygml/fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml"


def subdivided_features(level: int) -> np.ndarray:
    """(16 · 4^level, 3) normalized triangle centroids of the subdivided FZK-Haus."""
    mesh = next(iter(cms.read(FZK)))
    tris = mesh.vertices[mesh.faces]  # (m, 3, 3)
    for _ in range(level):  # midpoint split, vectorized
        a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        tris = np.stack(
            [np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))], axis=1
        ).reshape(-1, 3, 3)
    fine = cms.BuildingMesh(
        f"{mesh.id}/subdivided{level}", tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3)
    )
    normed, _ = cms.normalize(fine)
    return np.ascontiguousarray(normed.face_centroids)


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def med(xs):
    return statistics.median(xs)


def pct(a, b):
    return 100.0 * (a - b) / b


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=8, help="midpoint subdivisions (8: 1,048,576 faces)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=5, help="random states for the best-inertia comparison")
    args = ap.parse_args(argv)

    import sklearn
    from sklearn.cluster import KMeans
    from threadpoolctl import threadpool_info, threadpool_limits

    X = subdivided_features(args.level)
    k = 5
    r = args.repeats
    print(
        f"features: {X.shape[0]:,} normalized centroids of the FZK-Haus subdivided {args.level}x "
        f"({X.dtype}, {X.nbytes / 2**20:.0f} MiB), k={k}"
    )
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, scikit-learn {sklearn.__version__}, "
        f"{os.cpu_count()} CPUs; sklearn threads: "
        + ", ".join(f"{i['internal_api']}={i['num_threads']}" for i in threadpool_info())
    )
    print(f"load average at start: {os.getloadavg()[0]:.2f}")

    def sk(init, tol, seed=None):
        km = KMeans(n_clusters=k, init=init, n_init=1, algorithm="lloyd", tol=tol, random_state=seed)
        km.fit(X)
        return km

    # warm-up both (imports, thread pools, page faults)
    kmeans_pp(X[:100_000], k, rng=0)
    sk("k-means++", 1e-4, 0)

    # ---------------------------------------------------------------- A
    print("\nA. same initial centres (D² seeds), both until no label changes (sklearn tol=0)")
    ta, ts, t1s, cpu = [], [], [], {"kmeans_pp": 0.0, "sklearn": 0.0, "sklearn 1 thread": 0.0}
    it_m = it_s = 0
    for s in range(r):
        C = X[seed_centers(X, k, seeding="d2", rng=s)]
        c0 = time.process_time()
        t1, mine = timed(lambda C=C: kmeans_pp(X, k, init=C))
        c1 = time.process_time()
        t2, ref = timed(lambda C=C: sk(C, 0.0))
        c2 = time.process_time()
        with threadpool_limits(limits=1, user_api="openmp"):
            t3, ref1 = timed(lambda C=C: sk(C, 0.0))
        c3 = time.process_time()
        cpu["kmeans_pp"] += c1 - c0
        cpu["sklearn"] += c2 - c1
        cpu["sklearn 1 thread"] += c3 - c2
        ta.append(t1)
        ts.append(t2)
        t1s.append(t3)
        it_m += mine.n_iter
        it_s += ref.n_iter_
        agree = float(np.mean(mine.labels == ref.labels_))
        print(
            f"  seed {s}: kmeans_pp {t1:6.3f} s  n_iter {mine.n_iter:3d}  inertia {mine.inertia:.6f} | "
            f"sklearn {t2:6.3f} s (1 thread {t3:6.3f} s)  n_iter {ref.n_iter_:3d}  inertia {ref.inertia_:.6f} | "
            f"labels equal {agree:.4%}  inertia diff {pct(mine.inertia, ref.inertia_):+.2e} %"
        )
        assert ref1.n_iter_ == ref.n_iter_
    print(
        f"  median wall: kmeans_pp {med(ta):.3f} s, sklearn {med(ts):.3f} s, sklearn 1 thread {med(t1s):.3f} s"
        f" -> time ratio {med(ta) / med(ts):.2f} (target <= 1.5), vs 1 thread {med(ta) / med(t1s):.2f}"
    )
    print(
        f"  per iteration: kmeans_pp {1e3 * sum(ta) / it_m:.1f} ms, sklearn {1e3 * sum(ts) / it_s:.1f} ms, "
        f"sklearn 1 thread {1e3 * sum(t1s) / it_s:.1f} ms; CPU seconds (all threads, {r} runs): "
        + ", ".join(f"{n} {v:.2f}" for n, v in cpu.items())
    )

    # ---------------------------------------------------------------- B
    print(
        "\nB. whole fit, each with its own k-means++ "
        "(sklearn: KMeans(n_clusters=5, init='k-means++', n_init=1, algorithm='lloyd'), tol=1e-4)"
    )
    variants = {
        "kmeans_pp d2 (tol=0)": lambda s: kmeans_pp(X, k, seeding="d2", rng=s),
        "kmeans_pp d2 tol=1e-4": lambda s: kmeans_pp(X, k, seeding="d2", rng=s, tol=1e-4),
        "kmeans_pp paper (tol=0)": lambda s: kmeans_pp(X, k, seeding="paper", rng=s),
        "sklearn k-means++": lambda s: sk("k-means++", 1e-4, s),
    }
    times = {name: [] for name in variants}
    iters = {name: [] for name in variants}
    inert = {name: [] for name in variants}
    for s in range(r):
        for name, fn in variants.items():
            t, res = timed(lambda fn=fn, s=s: fn(s))
            times[name].append(t)
            iters[name].append(res.n_iter if hasattr(res, "n_iter") else res.n_iter_)
            inert[name].append(res.inertia if hasattr(res, "inertia") else res.inertia_)
    ref_t = med(times["sklearn k-means++"])
    ref_i = med(inert["sklearn k-means++"])
    for name in variants:
        print(
            f"  {name:24s} median {med(times[name]):6.3f} s  ratio {med(times[name]) / ref_t:5.2f}  "
            f"n_iter {iters[name]}  median inertia {med(inert[name]):.6f} "
            f"({pct(med(inert[name]), ref_i):+.3f} % vs sklearn)"
        )

    # ---------------------------------------------------------------- C
    print(f"\nC. best inertia over random states 0..{args.seeds - 1}")
    best = {}
    for name, fn in (
        ("kmeans_pp d2", lambda s: kmeans_pp(X, k, seeding="d2", rng=s).inertia),
        ("kmeans_pp paper", lambda s: kmeans_pp(X, k, seeding="paper", rng=s).inertia),
        ("sklearn k-means++", lambda s: sk("k-means++", 1e-4, s).inertia_),
    ):
        vals = [fn(s) for s in range(args.seeds)]
        best[name] = min(vals)
        print(f"  {name:18s} best {best[name]:.6f}  all {', '.join(f'{v:.4f}' for v in vals)}")
    for name in ("kmeans_pp d2", "kmeans_pp paper"):
        print(f"  {name} vs sklearn: {pct(best[name], best['sklearn k-means++']):+.3f} % (target within 1 %)")
    print(f"\nload average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
