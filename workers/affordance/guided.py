"""[Veres20]'s guided network (§II-C, Fig. 1) on CPU PyTorch: the second affordance model.

A rasterised top surface (``GRID``² occupancy in [−1, 1], ``PITCH`` m a pixel, centred on the
surface's centroid, table axes) is encoded by a shared CNN; each support's grasp pixel picks a
feature vector (bilinear weights on the feature grid), merged with an MLP of its standardised
force/torque; supports are averaged over successes and failures (zero when a class is empty,
[Veres20]'s k = 0), tiled, fused with the query grid by 1×1 convolutions and upsampled to the
map. Trained with [Veres20] eq. 1 at the query's grasp point. Same predict API as
:class:`workers.affordance.model.AffordanceModel`. Needs the optional ``graspdb[guided]``
extra (torch); saved without pickle (``guided.npz`` + ``guided.json``). Sizes and why:
docs/methods/affordance.md § The guided network.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn
from torch.nn import functional as F

from workers.affordance.com import ComEstimate, PhysicsPrior
from workers.affordance.features import Observation
from workers.affordance.history import HistoryBatch, OneHistoryPredictor

GRID = 32
PITCH = 0.008
FILTERS = (16, 32, 32)
HIDDEN = 64
DOWNSAMPLE = 4
FORMAT = "graspdb-affordance-guided-1"
WEIGHTS_FILE, META_FILE = "guided.npz", "guided.json"


@dataclass(frozen=True)
class TrainParams:
    """Optimisation of [Veres20] §IV-B (Adam 5e-4, β = (0.5, 0.999), weight decay 2e-4)."""

    epochs: int = 30
    k: int = 5
    lr: float = 5e-4
    betas: tuple[float, float] = (0.5, 0.999)
    weight_decay: float = 2e-4
    flips: bool = True
    threads: int = 2


def raster(xy: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Occupancy image of a top surface, ``(n, 2)`` metres -> ``(GRID, GRID)`` float32 in {−1, 1}.

    Row i, column j is the pixel centred at ``centre + ((j, i) + 0.5 − GRID/2) · PITCH``; it is
    occupied when an object point lies within 0.75 of the larger of the point spacing and PITCH.
    """
    offsets = (np.arange(GRID) + 0.5 - GRID / 2) * PITCH
    px = np.stack(np.meshgrid(offsets, offsets), axis=-1).reshape(-1, 2) + centre
    tree = cKDTree(xy)
    spacing = np.median(tree.query(xy, k=2)[0][:, 1]) if len(xy) > 1 else PITCH
    d = tree.query(px)[0]
    return np.where(d <= 0.75 * max(spacing, PITCH), 1.0, -1.0).reshape(GRID, GRID).astype(np.float32)


def to_pixels(xy: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Continuous pixel coordinates (column, row) of points ``(..., 2)`` metres in a view."""
    return (np.asarray(xy) - centre) / PITCH + GRID / 2 - 0.5


def reading(force: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """The F/T branch's input ``(..., 6)``: force (N) and torque (N·m) concatenated."""
    return np.concatenate([force, torque], axis=-1).astype(np.float32)


class GuidedNet(nn.Module):
    """Query encoder = exploration encoder (shared), F/T MLP, pooled supports, 1×1 decoder."""

    def __init__(self, filters: tuple[int, ...] = FILTERS, hidden: int = HIDDEN,
                 use_ft: bool = True):
        super().__init__()
        layers, c_in = [], 1
        for i, f in enumerate(filters):
            layers += [nn.Conv2d(c_in, f, 3, padding=1), nn.ReLU(), nn.Dropout2d(0.1),
                       nn.Conv2d(f, f, 3, padding=1), nn.ReLU(), nn.Dropout2d(0.1)]
            if i < len(filters) - 1:
                layers.append(nn.MaxPool2d(2))
            c_in = f
        self.encoder = nn.Sequential(*layers)
        c = filters[-1]
        self.use_ft = use_ft
        self.ft = nn.Sequential(nn.Linear(6, hidden), nn.ReLU(), nn.Dropout(0.5))
        self.merge = nn.Sequential(nn.Linear(c + hidden, c), nn.ReLU())
        self.decoder = nn.Sequential(nn.Conv2d(3 * c, c, 1), nn.ReLU(), nn.Conv2d(c, c, 1),
                                     nn.ReLU(), nn.Conv2d(c, 1, 1))

    def supports(self, feat: torch.Tensor, uv: torch.Tensor, ft: torch.Tensor) -> torch.Tensor:
        """Support vectors ``(S, C)`` from their views' features ``(S, C, g, g)``, grasp pixels
        ``uv (S, 2)`` (column, row of the image) and standardised readings ``ft (S, 6)``."""
        g = feat.shape[-1]
        cell = (uv + 0.5) / DOWNSAMPLE - 0.5  # feature-grid coordinates
        idx = torch.arange(g, dtype=feat.dtype)
        wx = torch.clamp(1 - (cell[:, :1] - idx).abs(), min=0)
        wy = torch.clamp(1 - (cell[:, 1:] - idx).abs(), min=0)
        w = wy[:, :, None] * wx[:, None, :]
        v = torch.einsum("schw,shw->sc", feat, w / w.sum(dim=(1, 2), keepdim=True).clamp(min=1e-6))
        if not self.use_ft:
            return v
        return self.merge(torch.cat([v, self.ft(ft)], dim=1))

    def decode(self, query: torch.Tensor, pos: torch.Tensor, neg: torch.Tensor) -> torch.Tensor:
        """Logit maps ``(Q, GRID, GRID)`` from query features ``(Q, C, g, g)`` and class means ``(Q, C)``."""
        g = query.shape[-1]
        tile = torch.cat([pos, neg], dim=1)[:, :, None, None].expand(-1, -1, g, g)
        logits = self.decoder(torch.cat([query, tile], dim=1))
        return F.interpolate(logits, size=(GRID, GRID), mode="bilinear", align_corners=False)[:, 0]


def pool(vectors: torch.Tensor, index: np.ndarray, success: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean support vector over successes and over failures of each episode.

    Parameters
    ----------
    vectors : (S, C) support vectors
    index : (Q, K) int — support of each slot, −1 empty
    success : (Q, K) bool

    Returns
    -------
    pos, neg : (Q, C) — zero where the class is empty ([Veres20] zeroes it at k = 0)
    """
    valid = torch.as_tensor(index >= 0)
    gathered = vectors[torch.as_tensor(np.maximum(index, 0))]  # (Q, K, C)
    out = []
    for mask in (valid & torch.as_tensor(success), valid & ~torch.as_tensor(success)):
        m = mask.to(vectors.dtype)[..., None]
        out.append((gathered * m).sum(dim=1) / m.sum(dim=1).clamp(min=1))
    return out[0], out[1]


def sample_map(logits: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """Bilinear logits of maps ``(Q, G, G)`` at pixel coordinates ``uv (Q, m, 2)`` -> ``(Q, m)``."""
    grid = (uv + 0.5) / GRID * 2 - 1
    return F.grid_sample(logits[:, None], grid[:, :, None, :], mode="bilinear",
                         padding_mode="border", align_corners=False)[:, 0, :, 0]


@dataclass(frozen=True)
class Views:
    """Attempts of one configuration, each with its own view (the observation before it).

    Attributes
    ----------
    images : (n, GRID, GRID) float32 — the view of each attempt
    uv : (n, 2) float — its grasp point in its view, pixels (column, row)
    ft : (n, 6) float32 — its force and torque, N and N·m, in its view's (table) frame
    success : (n,) bool
    """

    images: np.ndarray
    uv: np.ndarray
    ft: np.ndarray
    success: np.ndarray


def flip_views(views: Views, horizontal: bool, vertical: bool) -> Views:
    """The episode mirrored: images, grasp pixels and readings (τ is a pseudovector)."""
    images, uv, ft = views.images, views.uv.copy(), views.ft.copy()
    if horizontal:  # x -> −x: F_x, τ_y, τ_z change sign
        images, uv[:, 0] = images[:, :, ::-1], GRID - 1 - uv[:, 0]
        ft[:, [0, 4, 5]] *= -1
    if vertical:  # y -> −y: F_y, τ_x, τ_z change sign
        images, uv[:, 1] = images[:, ::-1], GRID - 1 - uv[:, 1]
        ft[:, [1, 3, 5]] *= -1
    return Views(np.ascontiguousarray(images), uv, ft, views.success)


@dataclass
class GuidedModel(OneHistoryPredictor):
    """A trained guided network with the physics prior the service's estimates use."""

    net: GuidedNet
    prior: PhysicsPrior
    ft_mean: np.ndarray
    ft_std: np.ndarray
    params: TrainParams = field(default_factory=TrainParams)
    variant: str = "guided"

    def _ft(self, ft: np.ndarray) -> torch.Tensor:
        return torch.as_tensor((ft - self.ft_mean) / self.ft_std, dtype=torch.float32)

    @staticmethod
    def empty_views() -> Views:
        """One blank view, for ``predict_views`` with no supports (k = 0)."""
        return Views(-np.ones((1, GRID, GRID), np.float32), np.full((1, 2), GRID / 2),
                     np.zeros((1, 6), np.float32), np.zeros(1, dtype=bool))

    def predict_views(self, views: Views, supports: np.ndarray, query_images: np.ndarray,
                      query_uv: np.ndarray) -> np.ndarray:
        """p(success) in Q query views given supports in their own views.

        Parameters
        ----------
        views : Views — the attempts the supports index, each in its own view
        supports : (Q, K) int — support attempts of each query, −1 empty
        query_images : (Q, GRID, GRID) float32 — the view of each query
        query_uv : (Q, m, 2) float — points to score in that view, pixels

        Returns
        -------
        (Q, m) float
        """
        self.net.eval()
        with torch.no_grad():
            feat = self.net.encoder(torch.as_tensor(views.images[:, None]))
            vec = self.net.supports(feat, torch.as_tensor(views.uv, dtype=torch.float32),
                                    self._ft(views.ft))
            pos, neg = pool(vec, supports, views.success[np.maximum(supports, 0)])
            q_feat = self.net.encoder(torch.as_tensor(np.ascontiguousarray(query_images)[:, None]))
            logits = self.net.decode(q_feat, pos, neg)
            uv = torch.as_tensor(query_uv, dtype=torch.float32)
            return torch.sigmoid(sample_map(logits, uv)).numpy().astype(np.float64)

    def predict_rows(self, obs: Observation, batch: HistoryBatch, hist_index: np.ndarray,
                     queries: np.ndarray, query_index: np.ndarray,
                     estimate: ComEstimate | None = None) -> np.ndarray:
        """Success probability for (history, query) rows, ``(r,)``; every attempt is in the
        table frame of ``obs``, so supports share the query's view (``estimate`` is unused)."""
        if len(query_index) == 0:
            return np.zeros(0)
        centre = obs.centre
        image = torch.as_tensor(raster(obs.xy, centre)[None, None])
        H, K = batch.valid.shape
        self.net.eval()
        with torch.no_grad():
            feat = self.net.encoder(image)
            uv = torch.as_tensor(to_pixels(batch.position[..., :2].reshape(-1, 2), centre),
                                 dtype=torch.float32)
            vec = self.net.supports(feat.expand(H * K, -1, -1, -1), uv,
                                    self._ft(reading(batch.force, batch.torque).reshape(-1, 6)))
            index = np.where(batch.valid, np.arange(H * K).reshape(H, K), -1)
            pos, neg = pool(vec, index, batch.success)
            logits = self.net.decode(feat.expand(H, -1, -1, -1), pos, neg)
            q_uv = torch.as_tensor(to_pixels(queries[query_index], centre), dtype=torch.float32)
            out = torch.zeros(len(query_index))
            for h in np.unique(hist_index):
                rows = np.flatnonzero(hist_index == h)
                out[rows] = torch.sigmoid(sample_map(logits[h:h + 1], q_uv[rows][None])[0])
        return out.numpy().astype(np.float64)

    def save(self, directory: Path) -> list[Path]:
        """Write ``guided.npz`` (weights) and ``guided.json`` (the rest); returns both paths."""
        directory.mkdir(parents=True, exist_ok=True)
        arrays = {k: v.detach().numpy() for k, v in self.net.state_dict().items()}
        np.savez(directory / WEIGHTS_FILE, **arrays)
        meta = {"format": FORMAT, "prior": self.prior.to_dict(), "ft_mean": self.ft_mean.tolist(),
                "ft_std": self.ft_std.tolist(), "use_ft": self.net.use_ft,
                "params": {k: list(v) if isinstance(v, tuple) else v
                           for k, v in self.params.__dict__.items()}}
        (directory / META_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        return [directory / WEIGHTS_FILE, directory / META_FILE]

    @classmethod
    def load(cls, directory: Path) -> GuidedModel:
        """Read a model written by :meth:`save` (no pickle: ``allow_pickle=False``)."""
        meta = json.loads((directory / META_FILE).read_text())
        if meta.get("format") != FORMAT:
            raise ValueError(f"{directory / META_FILE}: not a {FORMAT} model")
        net = GuidedNet(use_ft=meta["use_ft"])
        with np.load(directory / WEIGHTS_FILE, allow_pickle=False) as z:
            net.load_state_dict({k: torch.as_tensor(z[k]) for k in z.files})
        params = TrainParams(**{k: tuple(v) if isinstance(v, list) else v
                                for k, v in meta["params"].items()})
        return cls(net, PhysicsPrior(**meta["prior"]), np.asarray(meta["ft_mean"]),
                   np.asarray(meta["ft_std"]), params)


def fit_guided(configs: list[Views], prior: PhysicsPrior, seed: int,
               params: TrainParams = TrainParams(), use_ft: bool = True) -> tuple[GuidedModel, list[float]]:
    """Train on configurations' attempts: each attempt is a query with ``params.k`` random others.

    One step is one configuration: its views are encoded once and every attempt is the query of
    one episode ([Veres20] §IV-B draws a configuration, a query and k supports). Whole episodes
    are flipped (query, supports and readings together) with p = 0.5 per axis.

    Returns
    -------
    model : GuidedModel
    losses : mean training loss of each epoch
    """
    torch.manual_seed(seed)
    torch.set_num_threads(params.threads)
    rng = np.random.default_rng([seed, 41])
    ft_all = np.concatenate([v.ft for v in configs])
    ft_mean, ft_std = ft_all.mean(axis=0), ft_all.std(axis=0) + 1e-9
    model = GuidedModel(GuidedNet(use_ft=use_ft), prior, ft_mean, ft_std, params)
    opt = torch.optim.Adam(model.net.parameters(), lr=params.lr, betas=params.betas,
                           weight_decay=params.weight_decay)
    losses = []
    for _ in range(params.epochs):
        model.net.train()
        total, count = 0.0, 0
        for c in rng.permutation(len(configs)):
            views = configs[c]
            if params.flips:
                views = flip_views(views, *(rng.random(2) < 0.5))
            n = len(views.success)
            k = min(params.k, n - 1)
            order = np.argsort(rng.random((n, n)) + np.eye(n), axis=1)[:, :k]  # never the query
            feat = model.net.encoder(torch.as_tensor(views.images[:, None]))
            uv = torch.as_tensor(views.uv, dtype=torch.float32)
            vec = model.net.supports(feat, uv, model._ft(views.ft))
            pos, neg = pool(vec, order, views.success[order])
            logit = sample_map(model.net.decode(feat, pos, neg), uv[:, None])[:, 0]
            loss = F.binary_cross_entropy_with_logits(
                logit, torch.as_tensor(views.success, dtype=torch.float32))
            opt.zero_grad()
            loss.backward()
            opt.step()
            total, count = total + float(loss.detach()) * n, count + n
        losses.append(total / count)
    return model, losses

