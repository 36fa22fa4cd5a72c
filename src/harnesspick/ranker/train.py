"""Training the learned ranker in PyTorch (CPU), exported to ONNX for :class:`~harnesspick.ranker.onnx_ranker.
LearnedRanker`. Needs the ``[train]`` extra (``pip install -e ".[train]"``; torch is imported only here).

**Network** (``ASPNetSmall``), sized for a CPU: the view is encoded once by a small ResNet-style encoder (16 / 32 /
64 channels, one residual block per stage; 224 -> 56 -> 28 -> 14 px), and every candidate is scored from the
encoder's features bilinearly sampled at its point (``grid_sample``, from the 28 and 14 px stages) together with the
view's pooled features, by an MLP with one output per action: P(action succeeds | view, grasp). About 0.14 M
parameters and 0.06 GMAC per view (all candidates of a view share it), against the original's 50-layer network at
5.5 GMAC per image and grasp.

**Training**: binary cross-entropy on the known (view, grasp, action) targets only (a mask), Adam, rotation (any
angle) and mirror augmentation with the point moved alike (:func:`harnesspick.ranker.view.augment`). The data are
split by bin, never by sample (``val_fraction`` of the bins, chosen by a hash of the bin's key so a bin stays on its
side when the data grow). Saved: the ONNX model and its card (``.json``: command, data, metrics), ``metrics.json``
(per epoch: losses, held-out accuracy, AUC, expected calibration error) and ``training.png`` (the curves and the
held-out reliability diagram).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harnesspick.experiments.ranker_data import N_ACTIONS, Sample, complexity_table, dataset_summary, load_samples
from harnesspick.ranker.view import HEIGHT_SCALE, VIEW_SIZE, augment

MODEL_VERSION = 1


def _torch() -> Any:
    try:
        import torch
    except ImportError as e:  # pragma: no cover - the message is the point
        raise ImportError(
            "training the ranker needs PyTorch: pip install -e \".[train]\" (torch==2.13.0, the CPU build on this"
            " project's machines; elsewhere: pip install torch --index-url https://download.pytorch.org/whl/cpu)"
        ) from e
    return torch


def build_network(width: int = 16) -> Any:
    """The ASPNet-style CPU network (a ``torch.nn.Module``): forward(view (B, 1, 224, 224), points (B, K, 2)) ->
    probabilities (B, K, 7)."""
    torch = _torch()
    nn = torch.nn
    f = torch.nn.functional

    class Block(nn.Module):  # type: ignore[name-defined]
        def __init__(self, c: int):
            super().__init__()
            self.a = nn.Conv2d(c, c, 3, padding=1, bias=False)
            self.na = nn.BatchNorm2d(c)
            self.b = nn.Conv2d(c, c, 3, padding=1, bias=False)
            self.nb = nn.BatchNorm2d(c)

        def forward(self, x):
            return f.relu(x + self.nb(self.b(f.relu(self.na(self.a(x))))))

    class ASPNetSmall(nn.Module):  # type: ignore[name-defined]
        def __init__(self, w: int):
            super().__init__()
            c1, c2, c3 = w, 2 * w, 4 * w
            self.stem = nn.Sequential(  # 224 -> 56
                nn.Conv2d(1, c1, 5, stride=2, padding=2, bias=False), nn.BatchNorm2d(c1), nn.ReLU(),
                nn.MaxPool2d(2), Block(c1))
            self.stage2 = nn.Sequential(  # 56 -> 28
                nn.Conv2d(c1, c2, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(c2), nn.ReLU(), Block(c2))
            self.stage3 = nn.Sequential(  # 28 -> 14
                nn.Conv2d(c2, c3, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(c3), nn.ReLU(), Block(c3))
            self.head = nn.Sequential(nn.Linear(c2 + 2 * c3 + 2, 64), nn.ReLU(), nn.Linear(64, N_ACTIONS))

        def forward(self, view, points):
            f2 = self.stage2(self.stem(view))  # (B, 2w, 28, 28): about 8 mm per cell on a 0.4 m bin
            f3 = self.stage3(f2)  # (B, 4w, 14, 14)
            grid = points.unsqueeze(2)  # (B, K, 1, 2)

            def at(feat):
                s = f.grid_sample(feat, grid, mode="bilinear", padding_mode="border", align_corners=False)
                return s.squeeze(3).permute(0, 2, 1)  # (B, K, C)

            local2, local3 = at(f2), at(f3)
            glob = f3.mean(dim=(2, 3)).unsqueeze(1).expand(-1, local3.shape[1], -1)
            x = torch.cat([local2, local3, glob, points], dim=2)
            return torch.sigmoid(self.head(x))

    return ASPNetSmall(width)


def split_by_bin(samples: list[Sample], val_fraction: float) -> tuple[list[Sample], list[Sample]]:
    """Train and held-out samples, a bin wholly on one side (by a hash of its key, stable as data grow)."""
    def held_out(key: str) -> bool:
        return int(hashlib.sha256(key.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF < val_fraction

    train = [s for s in samples if not held_out(s.bin_key)]
    val = [s for s in samples if held_out(s.bin_key)]
    return train, val


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (the chance a positive outranks a negative; ties half); NaN if one class only."""
    scores, labels = np.asarray(scores, float), np.asarray(labels, bool)
    pos, neg = scores[labels], scores[~labels]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    order = np.argsort(np.concatenate([pos, neg]), kind="mergesort")
    ranks = np.empty(len(order))
    allv = np.concatenate([pos, neg])[order]
    # average ranks over ties
    i = 0
    while i < len(allv):
        j = i
        while j + 1 < len(allv) and allv[j + 1] == allv[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2 + 1
        i = j + 1
    r_pos = ranks[: len(pos)].sum()
    return float((r_pos - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def calibration(probs: np.ndarray, labels: np.ndarray, bins: int = 10) -> tuple[float, list[dict]]:
    """Expected calibration error and the reliability table (per probability bin: mean predicted, observed, count)."""
    probs, labels = np.asarray(probs, float), np.asarray(labels, float)
    edges = np.linspace(0, 1, bins + 1)
    table, ece = [], 0.0
    for k in range(bins):
        sel = (probs >= edges[k]) & ((probs < edges[k + 1]) if k < bins - 1 else (probs <= 1))
        if sel.any():
            table.append({"lo": edges[k], "hi": edges[k + 1], "predicted": float(probs[sel].mean()),
                          "observed": float(labels[sel].mean()), "count": int(sel.sum())})
            ece += sel.sum() / len(probs) * abs(probs[sel].mean() - labels[sel].mean())
    return float(ece), table


@dataclass
class TrainSettings:
    epochs: int = 30
    batch: int = 16
    lr: float = 2e-3
    weight_decay: float = 1e-4
    width: int = 16
    val_fraction: float = 0.2
    monotone: bool = True
    seed: int = 0
    threads: int = 0
    """torch threads (0: torch's default)."""
    extra: dict = field(default_factory=dict)


def _arrays(samples: list[Sample]) -> tuple[np.ndarray, ...]:
    return (np.stack([s.view for s in samples]).astype(np.float32), np.stack([s.point for s in samples]),
            np.stack([s.target for s in samples]), np.stack([s.mask for s in samples]))


def _evaluate(net: Any, samples: list[Sample]) -> dict[str, Any]:
    torch = _torch()
    if not samples:
        return {"n": 0}
    v, p, t, m = _arrays(samples)
    net.eval()
    with torch.no_grad():
        prob = net(torch.from_numpy(v[:, None]), torch.from_numpy(p[:, None].astype(np.float32)))[:, 0].numpy()
    known = m > 0
    pr, lb = prob[known], t[known]
    eps = 1e-6
    loss = float(-(lb * np.log(pr + eps) + (1 - lb) * np.log(1 - pr + eps)).mean())
    ece, table = calibration(pr, lb)
    a0 = m[:, 0] > 0
    return {"n": len(samples), "targets": int(known.sum()), "loss": loss,
            "accuracy": float(((pr >= 0.5) == (lb > 0.5)).mean()), "auc": auc(pr, lb),
            "auc_direct_lift": auc(prob[a0, 0], t[a0, 0]), "positive_rate": float(lb.mean()), "ece": ece,
            "reliability": table}


def train(data: Sequence[str | Path], out: str | Path, settings: TrainSettings | None = None, command: str = "",
          log: Any = print) -> dict[str, Any]:
    """Train on the dataset folders ``data``, write ``out``/aspnet_small.onnx with its card, metrics.json and
    training.png; returns the card."""
    torch = _torch()
    s = settings or TrainSettings()
    torch.manual_seed(s.seed)
    if s.threads:
        torch.set_num_threads(s.threads)
    rng = np.random.default_rng(s.seed)
    samples: list[Sample] = []
    for d in data:
        samples += load_samples(d, monotone=s.monotone)
    train_s, val_s = split_by_bin(samples, s.val_fraction)
    if not train_s:
        raise ValueError(f"no labelled samples to train on in {[str(d) for d in data]}")
    net = build_network(s.width)
    opt = torch.optim.Adam(net.parameters(), lr=s.lr, weight_decay=s.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, s.epochs))
    v_tr, p_tr, t_tr, m_tr = _arrays(train_s)
    history = []
    t0 = time.perf_counter()
    for epoch in range(s.epochs):
        net.train()
        order = rng.permutation(len(train_s))
        losses = []
        for b0 in range(0, len(order), s.batch):
            idx = order[b0 : b0 + s.batch]
            vs, ps = [], []
            for i in idx:
                va, pa = augment(v_tr[i], p_tr[i][None], rng.uniform(0, 2 * math.pi), bool(rng.integers(2)))
                vs.append(va)
                ps.append(pa)
            v = torch.from_numpy(np.stack(vs)[:, None])
            p = torch.from_numpy(np.stack(ps).astype(np.float32))  # (B, 1, 2)
            t = torch.from_numpy(t_tr[idx])
            m = torch.from_numpy(m_tr[idx])
            prob = net(v, p)[:, 0].clamp(1e-6, 1 - 1e-6)
            loss = -((t * prob.log() + (1 - t) * (1 - prob).log()) * m).sum() / m.sum().clamp(min=1)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        sched.step()
        ev = _evaluate(net, val_s)
        history.append({"epoch": epoch + 1, "train_loss": float(np.mean(losses)),
                        **{f"val_{k}": v for k, v in ev.items() if k != "reliability"}})
        log(f"epoch {epoch + 1}/{s.epochs}: train loss {history[-1]['train_loss']:.3f}, held-out loss"
            f" {ev.get('loss', float('nan')):.3f}, accuracy {ev.get('accuracy', float('nan')):.2f},"
            f" AUC {ev.get('auc', float('nan')):.2f}")
    final_val = _evaluate(net, val_s)
    final_train = _evaluate(net, train_s)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    onnx_path = out / "aspnet_small.onnx"
    export_onnx(net, onnx_path)
    summaries = {str(d): dataset_summary(d) for d in data}
    bins = sorted({x.bin_key for x in samples})
    card = {
        "name": "aspnet-small", "version": MODEL_VERSION, "command": command,
        "input": {"view_size": VIEW_SIZE, "height_scale": HEIGHT_SCALE},
        "actions": ["a_dl", "a_h", "a_hs", "a_f", "a_fs", "a_tf", "a_tfs"],
        "data": {"folders": summaries, "bins": bins, "held_out_bins": sorted({x.bin_key for x in val_s}),
                 "samples_train": len(train_s), "samples_held_out": len(val_s)},
        "settings": {k: v for k, v in s.__dict__.items()},
        "metrics": {"held_out": final_val, "train": {k: v for k, v in final_train.items() if k != "reliability"}},
        "parameters": int(sum(p.numel() for p in net.parameters())),
        "train_wall_s": round(time.perf_counter() - t0, 1),
    }
    card_path = out / "aspnet_small.json"
    card_path.write_text(json.dumps(card, indent=1))  # the ranker loads its model with its card
    card["table2"] = {"all_bins": complexity_table(data, onnx_path),
                      "held_out_bins": complexity_table(data, onnx_path, {x.bin_key for x in val_s})}
    card_path.write_text(json.dumps(card, indent=1))
    (out / "metrics.json").write_text(json.dumps({"history": history, "held_out": final_val}, indent=1))
    plot_training(history, final_val, out / "training.png")
    return card


def export_onnx(net: Any, path: Path) -> None:
    """The network as ONNX: inputs ``view`` (1, 1, 224, 224) and ``points`` (1, K, 2), output ``probs`` (1, K, 7)."""
    import logging

    torch = _torch()
    net.eval()
    # the exporter logs a warning per torchvision operator it cannot register (none is used here)
    logging.getLogger("torch.onnx").setLevel(logging.ERROR)
    v = torch.zeros(1, 1, VIEW_SIZE, VIEW_SIZE)
    p = torch.zeros(1, 5, 2)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # deprecations inside torch.export, not in this code
        torch.onnx.export(net, (v, p), str(path), input_names=["view", "points"], output_names=["probs"],
                          dynamic_shapes=({}, {1: torch.export.Dim("k", min=1, max=4096)}), dynamo=True,
                          opset_version=18, external_data=False, verbose=False)
    # the exported graph must compute what the network does (checked on a random view and 7 points)
    import onnxruntime as ort

    g = torch.Generator().manual_seed(0)
    v = torch.rand(1, 1, VIEW_SIZE, VIEW_SIZE, generator=g) * 0.8
    p = torch.rand(1, 7, 2, generator=g) * 1.8 - 0.9
    with torch.no_grad():
        ref = net(v, p).numpy()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (got,) = sess.run(None, {"view": v.numpy(), "points": p.numpy()})
    err = float(np.abs(np.asarray(got) - ref).max())
    if err > 1e-4:
        raise RuntimeError(f"the ONNX export of the ranker differs from the network by {err:.2e}: not saved as good")


def plot_training(history: list[dict], val: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    ep = [h["epoch"] for h in history]
    ax[0].plot(ep, [h["train_loss"] for h in history], label="train")
    ax[0].plot(ep, [h.get("val_loss", np.nan) for h in history], label="held-out bins")
    ax[0].set(xlabel="epoch", ylabel="BCE", title="loss")
    ax[0].legend()
    ax[1].plot(ep, [h.get("val_auc", np.nan) for h in history], label="AUC")
    ax[1].plot(ep, [h.get("val_accuracy", np.nan) for h in history], label="accuracy")
    ax[1].set(xlabel="epoch", ylim=(0, 1), title="held-out bins")
    ax[1].legend()
    rel = val.get("reliability", [])
    ax[2].plot([0, 1], [0, 1], "k:", lw=1)
    if rel:
        ax[2].plot([r["predicted"] for r in rel], [r["observed"] for r in rel], "o-")
        for r in rel:
            ax[2].annotate(str(r["count"]), (r["predicted"], r["observed"]), fontsize=7)
    ax[2].set(xlabel="predicted P(success)", ylabel="observed", xlim=(0, 1), ylim=(0, 1),
              title=f"calibration (ECE {val.get('ece', float('nan')):.2f})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
