"""``graspdb eval shape``: global shape from local similarity, [Bohg16] Fig. 8 and Fig. 9 (§V-D).

Per set and stand-off, a forest trained on the train split retrieves, for each test exemplar it
classifies positive, the set S of training exemplars in the leaves it reaches (eq. 9); each
member's model is placed in the query's frame by ``T_query_template · inv(T_exemplar_template)``.
Surface error (eq. 10–11): for every point sampled on a placed model, the distance (metres) to
the nearest point of the query's true model, binned by its distance from the template origin.
Methods (§V-D-2): forest, random leafs, unsupervised trees; Fig. 9 keeps positive exemplars only.

Simplification: bounded point counts and retrieved-set sizes (docs/methods/evaluations.md
"eval shape"). Writes ``docs/results/shape.md``, ``shape.json`` and the two figures.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from sklearn.ensemble import RandomTreesEmbedding
from sklearn.naive_bayes import BernoulliNB
from tqdm import tqdm

from graspdb.evals import _common as common
from models_store.build.forests import FOREST_PARAMS, fit_forest
from models_store.sets import EVAL_SETS
from workers.classify.forest import positive_probability
from workers.classify.leaf_index import LeafIndex, build_leaf_index
from workers.classify.retrieval import exemplar_transforms, template_frames

METHODS = ("forest", "random leafs", "unsupervised")
PAPER_ORDER = ("forest", "unsupervised", "random leafs")
"""[Bohg16] Fig. 8: lowest error first."""
COLOURS = {"forest": "tab:red", "random leafs": "tab:blue", "unsupervised": "tab:green"}
BIN_EDGES = np.round(np.arange(0.0, 0.3001, 0.01), 4)
"""Distance-from-template-centre bins (metres): 1 cm wide, 0–30 cm."""
MODEL_POINTS = 200
TRUTH_POINTS = 4000
MAX_EXEMPLARS = 200
MAX_QUERIES = 150
REPORT_RADII = (0.05, 0.10, 0.20)
"""Radii (metres) whose bins the table reports; the paper quotes the error at 20 cm."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("shape", help="[Bohg16] Fig. 8–9: surface error of retrieved shapes",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_arguments(parser)
    parser.add_argument("--queries", type=int, default=MAX_QUERIES,
                        help=f"positive-classified test queries per set and stand-off ({MAX_QUERIES})")
    parser.add_argument("--model-points", type=int, default=MODEL_POINTS,
                        help=f"surface samples per retrieved model ({MODEL_POINTS})")
    parser.set_defaults(func=run)


@dataclass
class ErrorBins:
    """Streaming mean and standard deviation of surface errors per distance bin.

    Attributes
    ----------
    edges : (b + 1,) float, metres
    count, total, squares : (b,) float
        Number, sum and sum of squares of the errors (metres) falling in each bin.
    queries : int
        Queries that contributed.
    """

    edges: np.ndarray = field(default_factory=lambda: BIN_EDGES.copy())
    count: np.ndarray = None
    total: np.ndarray = None
    squares: np.ndarray = None
    queries: int = 0

    def __post_init__(self):
        b = len(self.edges) - 1
        self.count = np.zeros(b) if self.count is None else self.count
        self.total = np.zeros(b) if self.total is None else self.total
        self.squares = np.zeros(b) if self.squares is None else self.squares

    def add(self, radius: np.ndarray, error: np.ndarray) -> None:
        """Add errors ``(n,)`` (metres) at distances ``(n,)`` from the template centre; beyond the last edge is dropped."""
        b = np.searchsorted(self.edges, radius, side="right") - 1
        ok = (b >= 0) & (b < len(self.count))
        self.count += np.bincount(b[ok], minlength=len(self.count))
        self.total += np.bincount(b[ok], weights=error[ok], minlength=len(self.count))
        self.squares += np.bincount(b[ok], weights=error[ok] ** 2, minlength=len(self.count))

    def mean(self) -> np.ndarray:
        """(b,) mean error per bin, metres; NaN where empty."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.total / self.count

    def std(self) -> np.ndarray:
        """(b,) standard deviation per bin, metres; NaN where empty."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(np.maximum(self.squares / self.count - self.mean() ** 2, 0.0))

    def overall(self) -> tuple[float, float]:
        """Mean and standard deviation over every binned error."""
        n = self.count.sum()
        if not n:
            return float("nan"), float("nan")
        m = self.total.sum() / n
        return float(m), float(np.sqrt(max(self.squares.sum() / n - m * m, 0.0)))

    def at(self, radius: float) -> tuple[float, float]:
        """Mean and standard deviation of the bin holding ``radius``."""
        b = int(np.searchsorted(self.edges, radius, side="right") - 1)
        return float(self.mean()[b]), float(self.std()[b])


@dataclass(frozen=True)
class Geometry:
    """What the surface error needs of every exemplar at one stand-off, and of every object.

    Attributes
    ----------
    grasps : (e, 4, 4) float
        Template frame of each exemplar's grasp (its hand axes, origin on the surface), object
        frame, metres.
    centres : (e, 3) float
        Template origin, object frame, metres.
    labels : (e,) uint8
        Grasp label.
    objects : (e,) int
        Object index of each exemplar.
    model_points : (o, m, 3) float
        Surface samples of each object's mesh, object frame (the retrieved models' P^k).
    truth : list of o cKDTree
        Trees over dense surface samples of each object (P^q).
    """

    grasps: np.ndarray
    centres: np.ndarray
    labels: np.ndarray
    objects: np.ndarray
    model_points: np.ndarray
    truth: list


def surface_errors(query_grasp: np.ndarray, centre: np.ndarray, truth: cKDTree, exemplar_grasps: np.ndarray,
                   model_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Surface errors of retrieved models against the query's true model ([Bohg16] eq. 10–11).

    Parameters
    ----------
    query_grasp : (4, 4) float
        The query's grasp, its object's frame.
    centre : (3,) float, metres
        The query's template origin, same frame.
    truth : cKDTree
        Over points sampled on the query's true model, same frame.
    exemplar_grasps : (k, 4, 4) float
        Each retrieved exemplar's grasp, its own object's frame.
    model_points : (k, m, 3) float, metres
        Points sampled on each retrieved exemplar's object, its object frame.

    Returns
    -------
    radius : (k · m,) float, metres
        Distance of each placed point from the template centre.
    error : (k · m,) float, metres
        Its distance to the nearest true-model point (the d of eq. 10).
    """
    T = exemplar_transforms(query_grasp, exemplar_grasps)  # (k, 4, 4)
    placed = np.einsum("kij,kmj->kmi", T[:, :3, :3], model_points) + T[:, None, :3, 3]
    placed = placed.reshape(-1, 3)
    error, _ = truth.query(placed, workers=1)
    return np.linalg.norm(placed - centre, axis=1), error


def method_errors(geometry: Geometry, index: LeafIndex, queries: np.ndarray, source_leaves: np.ndarray,
                  rng: np.random.Generator, *, max_exemplars: int = MAX_EXEMPLARS) -> dict[bool, ErrorBins]:
    """Binned surface errors of one retrieval method over its queries, all and positive-only.

    Parameters
    ----------
    geometry : Geometry
    index : LeafIndex
        Leaf → exemplar index of the trees that gave ``source_leaves``.
    queries : (q,) int
        Exemplar rows (into ``geometry``) whose true model and grasp the error is measured against.
    source_leaves : (q, T) int
        The leaves retrieval starts from: the query's own (forest, unsupervised) or another
        exemplar's (random leafs).
    rng : numpy Generator
        For the subsample of a retrieved set larger than ``max_exemplars``.

    Returns
    -------
    {False: ErrorBins over S, True: ErrorBins over S's positive members ([Bohg16] Fig. 9)}
    """
    out = {False: ErrorBins(), True: ErrorBins()}
    for q, leaves in zip(queries, source_leaves):
        members, _ = index.retrieve(leaves)
        for positive_only, bins in out.items():
            chosen = members[geometry.labels[members] == 1] if positive_only else members
            if not len(chosen):
                continue
            if len(chosen) > max_exemplars:
                chosen = rng.choice(chosen, size=max_exemplars, replace=False)
            radius, error = surface_errors(geometry.grasps[q], geometry.centres[q],
                                           geometry.truth[geometry.objects[q]], geometry.grasps[chosen],
                                           geometry.model_points[geometry.objects[chosen]])
            bins.add(radius, error)
            bins.queries += 1
    return out


def unsupervised_model(X_train: np.ndarray, y_train: np.ndarray, seed: int) -> tuple[RandomTreesEmbedding, BernoulliNB]:
    """The Unsupervised-Clustering baseline: totally random trees and a Bernoulli classifier on their leaves."""
    embedding = RandomTreesEmbedding(n_estimators=FOREST_PARAMS["n_estimators"], max_depth=None,
                                     min_samples_leaf=FOREST_PARAMS["min_samples_leaf"], random_state=seed,
                                     sparse_output=True).fit(X_train)
    return embedding, BernoulliNB().fit(embedding.transform(X_train), y_train)


def bernoulli_probability(embedding: RandomTreesEmbedding, bayes: BernoulliNB, X: np.ndarray) -> np.ndarray:
    """p(l = 1) of each row under the Bernoulli model, ``(n,)``; 0 if it never saw a positive."""
    if 1 not in bayes.classes_:
        return np.zeros(len(X))
    return bayes.predict_proba(embedding.transform(X))[:, list(bayes.classes_).index(1)]


def sample_surfaces(meshes: list[trimesh.Trimesh], n: int, seed: int) -> np.ndarray:
    """``(o, n, 3)`` area-uniform surface samples of each mesh, its own frame (seeded per object)."""
    return np.stack([np.asarray(trimesh.sample.sample_surface(m, n, seed=seed + i)[0]) for i, m in enumerate(meshes)])


def geometry_at(data: common.Data, standoff: int, meshes: list[trimesh.Trimesh], model_points: np.ndarray,
                seed: int) -> Geometry:
    """The :class:`Geometry` of every store exemplar at stand-off index ``standoff``."""
    table = data.table
    depth = np.nan_to_num(np.asarray(table.depth[:, standoff], dtype=np.float64), nan=table.standoffs[standoff])
    grasps = template_frames(table.grasp_matrix[:, standoff], depth)  # aligned at the surface (exemplar_transforms)
    centres = grasps[:, :3, 3]
    truth = [cKDTree(p) for p in sample_surfaces(meshes, TRUTH_POINTS, seed + 10_000)]
    return Geometry(grasps=grasps, centres=centres, labels=np.asarray(table.label[:, standoff]),
                    objects=np.asarray(table.object), model_points=model_points, truth=truth)


def evaluate_set(data: common.Data, geometry: Geometry, name: str, standoff: int, *, seed: int, n_queries: int,
                 max_exemplars: int = MAX_EXEMPLARS) -> dict:
    """All three methods on one set and stand-off.

    Returns
    -------
    dict
        ``{method: {False: ErrorBins, True: ErrorBins}}`` plus ``queries`` {method: count
        selected} and ``candidates`` {method: test rows classified positive}.
    """
    rng = np.random.default_rng([seed, standoff, EVAL_SETS.index(name)])
    train, test = data.rows(name, "train"), data.rows(name, "test")
    y = data.labels(train, standoff)
    forest = fit_forest(data.X[train], y, random_state=seed)
    forest_index = build_leaf_index(forest, data.X[train], exemplar=train)
    embedding, bayes = unsupervised_model(data.X[train], y, seed)
    embedding_index = build_leaf_index(embedding, data.X[train], exemplar=train)

    positive = test[positive_probability(forest, data.X[test]) > 0.5]
    unsupervised_positive = test[bernoulli_probability(embedding, bayes, data.X[test]) > 0.5]
    queries = rng.permutation(positive)[:n_queries]
    unsupervised_queries = rng.permutation(unsupervised_positive)[:n_queries]
    others = np.array([rng.choice(test[test != q]) for q in queries], dtype=np.int64)

    def leaves(model, rows: np.ndarray) -> np.ndarray:
        return model.apply(data.X[rows]) if len(rows) else np.empty((0, model.n_estimators), dtype=np.int64)

    return {
        "forest": method_errors(geometry, forest_index, queries, leaves(forest, queries), rng,
                                max_exemplars=max_exemplars),
        "random leafs": method_errors(geometry, forest_index, queries, leaves(forest, others), rng,
                                      max_exemplars=max_exemplars),
        "unsupervised": method_errors(geometry, embedding_index, unsupervised_queries,
                                      leaves(embedding, unsupervised_queries), rng, max_exemplars=max_exemplars),
        "candidates": {"forest": len(positive), "random leafs": len(positive),
                       "unsupervised": len(unsupervised_positive)},
        "test_rows": len(test),
    }


def merge(bins: list[ErrorBins]) -> ErrorBins:
    """The pooled :class:`ErrorBins` of several (same edges)."""
    out = ErrorBins()
    for b in bins:
        out.count += b.count
        out.total += b.total
        out.squares += b.squares
        out.queries += b.queries
    return out


def evaluate(data: common.Data, *, seed: int, n_queries: int = MAX_QUERIES, model_points: int = MODEL_POINTS,
             sets: tuple[str, ...] = EVAL_SETS, max_exemplars: int = MAX_EXEMPLARS, progress: bool = True) -> dict:
    """Every set, both stand-offs pooled: ``{set: {method: {positive_only: ErrorBins}}, …}`` with counts."""
    meshes = [data.store.load_mesh(str(o)) for o in data.table.object_ids]
    points = sample_surfaces(meshes, model_points, seed)
    n_standoffs = len(data.table.standoffs)
    geometries = [geometry_at(data, s, meshes, points, seed) for s in range(n_standoffs)]
    out = {}
    jobs = [(name, s) for name in sets for s in range(n_standoffs)]
    parts: dict[str, list[dict]] = {}
    for name, s in tqdm(jobs, desc="eval shape: sets × stand-offs", unit="cell", disable=not progress):
        parts.setdefault(name, []).append(evaluate_set(data, geometries[s], name, s, seed=seed, n_queries=n_queries,
                                                       max_exemplars=max_exemplars))
    for name, cells in parts.items():
        out[name] = {m: {flag: merge([c[m][flag] for c in cells]) for flag in (False, True)} for m in METHODS}
        out[name]["candidates"] = {m: sum(c["candidates"][m] for c in cells) for m in METHODS}
        out[name]["test_rows"] = sum(c["test_rows"] for c in cells)
    return out


def curve_means(bins: dict[str, ErrorBins]) -> dict[str, float]:
    """Each method's mean over distance bins of its per-bin mean error, on the bins all of them fill.

    Comparing the pooled means would mix in how far from the centre each method's retrieved
    models reach (the error grows with the distance); on common bins, each distance counts once.
    Methods without queries are left out; empty when fewer than two remain.
    """
    present = {m: b for m, b in bins.items() if b.queries}
    if len(present) < 2:
        return {}
    common_bins = np.logical_and.reduce([b.count > 0 for b in present.values()])
    if not common_bins.any():
        return {}
    return {m: float(np.mean(b.mean()[common_bins])) for m, b in present.items()}


def _cm(value: float, spread: float) -> str:
    return "—" if not np.isfinite(value) else f"{100 * value:.2f} ± {100 * spread:.2f}"


def render(result: dict, data: common.Data, seed: int, n_queries: int, model_points: int) -> str:
    """The markdown report: errors in cm per set, method and variant, then the claims checked."""
    rows = []
    for name, r in result.items():
        for flag in (False, True):
            for m in METHODS:
                b = r[m][flag]
                rows.append([name, "positive only" if flag else "all retrieved", m,
                             f"{b.queries} / {r['candidates'][m]}",
                             *[_cm(*b.at(x)) for x in REPORT_RADII], _cm(*b.overall())])
    claims = []
    for flag in (False, True):
        variant = "Fig. 9, positive only" if flag else "Fig. 8"
        for name, r in result.items():
            curve = curve_means({m: r[m][flag] for m in METHODS})
            if not curve:
                claims.append(f"- {variant}, {name}: fewer than two methods have queries; nothing to order.")
                continue
            order = sorted((v, m) for m, v in curve.items())
            text = " < ".join(f"{m} {100 * v:.2f} cm" for v, m in order)
            expected = [m for m in PAPER_ORDER if m in curve]
            paper = "matches" if [m for _, m in order] == expected else "differs from"
            claims.append(f"- {variant}, {name}: mean of the per-bin mean errors {text} — {paper} the "
                          "paper's ordering (forest < unsupervised < random leafs).")
    all_at_20 = result.get("all", {}).get("forest", {}).get(False)
    at20 = _cm(*all_at_20.at(0.20)) if all_at_20 is not None else "—"
    return "\n".join([
        "# Global shape from local similarity ([Bohg16] Fig. 8–9), test split",
        "",
        common.store_line(data.store),
        "",
        f"Forests {FOREST_PARAMS} per set and stand-off (train split, seed {seed}); queries: test exemplars "
        f"classified positive, at most {n_queries} per set and stand-off, both stand-offs pooled; "
        f"{model_points} surface points per retrieved model, {TRUTH_POINTS} on the true model; retrieved sets "
        f"above {MAX_EXEMPLARS} exemplars subsampled uniformly. Surface error = distance of each placed model "
        "point to the nearest true-model point (eq. 10), binned by the point's distance from the template "
        "centre. Command: `graspdb eval shape`.",
        "",
        "Mean ± std surface error in cm at 5 / 10 / 20 cm from the template centre (1 cm bins) and over all "
        "distances up to 30 cm; *queries* = queries with a non-empty retrieved set / test exemplars the method "
        "classified positive:",
        "",
        common.markdown_table(["set", "variant", "method", "queries", "@5 cm", "@10 cm", "@20 cm", "all ≤ 30 cm"], rows),
        "",
        f"Paper: ~2 cm mean error at 20 cm for *all* with the forest; here {at20} cm.",
        "",
        "## Orderings (generated from the numbers above)",
        "",
        "Per set: each method's per-bin mean error averaged over the distance bins that every method with "
        "queries fills (each distance counts once; the pooled means above also depend on how far each "
        "method's retrieved models reach).",
        "",
        *claims,
        "",
        "Figures: `shape_fig8.png` (all retrieved exemplars), `shape_fig9.png` (positive exemplars only).",
        "",
    ])


def plot(result: dict, positive_only: bool):
    """Fig. 8 (or 9): mean ± std surface error against the distance from the template centre, per set."""
    plt = common.pyplot()
    names = list(result)
    fig, axes = plt.subplots(1, len(names), figsize=(3.3 * len(names), 3.3), squeeze=False, sharey=True)
    centres = 100 * (BIN_EDGES[:-1] + BIN_EDGES[1:]) / 2
    for ax, name in zip(axes[0], names):
        for m in METHODS:
            b = result[name][m][positive_only]
            mean, std = 100 * b.mean(), 100 * b.std()
            ax.plot(centres, mean, color=COLOURS[m], label=f"{m} ({b.queries})")
            ax.fill_between(centres, mean - std, mean + std, color=COLOURS[m], alpha=0.15, lw=0)
        ax.set_title(name)
        ax.set_xlim(0, 100 * BIN_EDGES[-1])
        ax.set_xlabel("distance from template centre [cm]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel("surface error [cm]")
    which = "Fig. 9: positive exemplars only" if positive_only else "Fig. 8: all retrieved exemplars"
    fig.suptitle(f"[Bohg16] {which} (mean ± std; queries in brackets)", fontsize=9)
    fig.tight_layout()
    return fig


def to_json(result: dict) -> dict:
    """Per set, method and variant: bin edges, counts, mean and std (metres)."""
    doc = {}
    for name, r in result.items():
        doc[name] = {"candidates": r["candidates"], "test_rows": r["test_rows"]}
        for m in METHODS:
            doc[name][m] = {("positive_only" if flag else "all"): {
                "queries": b.queries, "count": b.count.tolist(), "mean": b.mean().tolist(),
                "std": b.std().tolist(), "overall": list(b.overall())} for flag, b in r[m].items()}
    return {"bin_edges": BIN_EDGES.tolist(), "sets": doc}


def run(args: argparse.Namespace) -> int:
    n_queries = min(args.queries, 10) if args.quick else args.queries
    model_points = min(args.model_points, 50) if args.quick else args.model_points
    data = common.load_data(common.open_store(args.store))
    result = evaluate(data, seed=args.seed, n_queries=n_queries, model_points=model_points)
    paths = common.write_outputs(args.out, "shape", render(result, data, args.seed, n_queries, model_points),
                                 {"shape_fig8": plot(result, False), "shape_fig9": plot(result, True)})
    return common.printed([*paths, common.write_json(args.out, "shape", {"seed": args.seed} | to_json(result), indent=None)])
