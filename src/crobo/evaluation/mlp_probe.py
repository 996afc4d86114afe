"""MLP probes: one hidden layer on standardised features, early-stopped on validation videos.

The nonlinear counterpart of `linear_probe`: a feature can hold what-is-where in a form a
hyperplane cannot read (a random ViT's [CLS], pooled pixels). Training: AdamW on the training
rows, the validation loss after every epoch, the weights of the best epoch kept (stopped after
`patience` epochs without improvement). Regression targets are standardised per column over the
present entries and the loss is the mean squared error over those; classifiers use cross-entropy
per label column. Seeded: the same inputs give the same probe.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


@dataclass(frozen=True)
class MLPSettings:
    """Args:
    hidden: width of the hidden layer.
    epochs: most passes over the training rows.
    patience: epochs without a better validation loss before stopping.
    batch, lr, weight_decay: AdamW settings.
    dropout: on the hidden layer.
    seed: initialisation and row order.
    """

    hidden: int = 512
    epochs: int = 100
    patience: int = 10
    batch: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-2
    dropout: float = 0.1
    seed: int = 0


class MLPProbe:
    """A fitted probe: `predict(X)` gives targets (regression) or labels (n, C) (classifier)."""

    def __init__(self, net: nn.Module, mu, sd, y_mu=None, y_sd=None, classes: int = 0, epoch=0):
        self.net, self.mu, self.sd = net, mu, sd
        self.y_mu, self.y_sd, self.classes, self.epoch = y_mu, y_sd, classes, epoch

    @torch.no_grad()
    def predict(self, X: np.ndarray) -> np.ndarray:
        x = torch.as_tensor((np.asarray(X, np.float64) - self.mu) / self.sd, dtype=torch.float32)
        out = self.net(x).double().numpy()  # (n, K) or (n, C*classes)
        if self.classes:
            return out.reshape(len(X), -1, self.classes).argmax(-1)  # (n, C)
        return out * self.y_sd + self.y_mu


def _net(dim: int, out: int, s: MLPSettings) -> nn.Module:
    return nn.Sequential(
        nn.Linear(dim, s.hidden), nn.GELU(), nn.Dropout(s.dropout), nn.Linear(s.hidden, out)
    )


def _train(Xtr, Ttr, Xva, Tva, out_dim: int, loss_fn, s: MLPSettings) -> tuple[nn.Module, int]:
    """AdamW with early stopping; returns the best epoch's network (eval mode) and that epoch.

    One thread: matrices this small gain nothing from more, and on a busy machine two threads
    ran 7x slower than one (47 s vs 7 s for 200 epochs of 2,000 rows)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _train_loop(Xtr, Ttr, Xva, Tva, out_dim, loss_fn, s)
    finally:
        torch.set_num_threads(threads)


def _train_loop(Xtr, Ttr, Xva, Tva, out_dim: int, loss_fn, s: MLPSettings):
    with torch.random.fork_rng():
        torch.manual_seed(s.seed)
        net = _net(Xtr.shape[1], out_dim, s)
        opt = torch.optim.AdamW(net.parameters(), lr=s.lr, weight_decay=s.weight_decay)
        gen = torch.Generator().manual_seed(s.seed)
        best, best_epoch, best_state, waited = float("inf"), 0, None, 0
        for epoch in range(1, s.epochs + 1):
            net.train()
            for idx in torch.randperm(len(Xtr), generator=gen).split(s.batch):
                loss = loss_fn(net(Xtr[idx]), *(t[idx] for t in Ttr))
                opt.zero_grad()
                loss.backward()
                opt.step()
            net.eval()
            with torch.no_grad():
                val = float(loss_fn(net(Xva), *Tva))
            if val < best * (1 - 1e-3):  # a better epoch must improve by 0.1%
                best, best_epoch, waited = val, epoch, 0
                best_state = {k: v.clone() for k, v in net.state_dict().items()}
            else:
                waited += 1
                if waited >= s.patience:
                    break
    net.load_state_dict(best_state)
    return net.eval(), best_epoch


def _standardise(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return X.mean(0), X.std(0) + 1e-8


def _tensor(x: np.ndarray, dtype=torch.float32) -> torch.Tensor:
    return torch.as_tensor(np.ascontiguousarray(x), dtype=dtype)


def masked_mse(pred: torch.Tensor, y: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    return ((pred - y) ** 2 * m).sum() / m.sum().clamp(min=1)


def fit_mlp_regression(Xtr, Ytr, Mtr, Xva, Yva, Mva, s: MLPSettings = MLPSettings()) -> MLPProbe:
    """X (n, D), Y (n, K) with presence masks M (n, K) bool."""
    mu, sd = _standardise(np.asarray(Xtr, np.float64))
    with np.errstate(invalid="ignore", divide="ignore"):
        y_mu = np.nan_to_num(np.where(Mtr, Ytr, 0).sum(0) / Mtr.sum(0))
        y_sd = np.sqrt(np.where(Mtr, (Ytr - y_mu) ** 2, 0).sum(0) / np.maximum(Mtr.sum(0), 1))
    y_sd = np.where(y_sd > 1e-8, y_sd, 1.0)

    def prep(X, Y, M):
        y = np.where(M, (Y - y_mu) / y_sd, 0.0)
        return _tensor((X - mu) / sd), (_tensor(y), _tensor(M))

    xtr, ttr = prep(Xtr, Ytr, Mtr)
    xva, tva = prep(Xva, Yva, Mva)
    net, epoch = _train(xtr, ttr, xva, tva, Ytr.shape[1], masked_mse, s)
    return MLPProbe(net, mu, sd, y_mu, y_sd, epoch=epoch)


def fit_mlp_classifier(
    Xtr, ytr, Xva, yva, classes: int, s: MLPSettings = MLPSettings()
) -> MLPProbe:
    """X (n, D), labels y (n, C) int in [0, classes)."""
    mu, sd = _standardise(np.asarray(Xtr, np.float64))
    C = ytr.shape[1]

    def ce(logits: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return F.cross_entropy(logits.reshape(-1, classes), y.reshape(-1))  # (n*C, classes)

    xtr, xva = _tensor((Xtr - mu) / sd), _tensor((Xva - mu) / sd)
    ttr, tva = (_tensor(ytr, torch.int64),), (_tensor(yva, torch.int64),)
    net, epoch = _train(xtr, ttr, xva, tva, C * classes, ce, s)
    return MLPProbe(net, mu, sd, classes=classes, epoch=epoch)
