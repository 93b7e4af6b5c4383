"""The learned reward of §3.4.5.3: a feed-forward net, 9 inputs -> P(recovered).

In the core, not in the drl plugin, because ``polaris train`` (polaris_cli/training.py)
trains it and its defaults are the train presets'; the plugin only plays the policy.

Thesis architecture: 9 inputs (the action, here the levels scaled to [-1, 1]), 20
hidden layers of 18 units, one sigmoid output, binary cross-entropy; learning rate
0.1, batch 20,000, 10,000 epochs (``THESIS_NET``).  The thesis does not name the
hidden activation or the optimiser; ``THESIS_NET`` uses sigmoid hidden units and
plain SGD, the reading closest to its text.  A 20-layer sigmoid stack trained by SGD
does not move off the class prior (vanishing gradients).  Measured on a separable toy
reward (9 inputs, 300 samples, tests/plugins/test_stepout_drl.py's data): thesis
settings (2,000 epochs) 54% held-out accuracy = the prior, loss stuck at 0.689; with
PyTorch's default init even ReLU/tanh + Adam stay at 54%; with Kaiming (ReLU) /
Xavier (tanh) init, tanh + Adam 98%, ReLU + Adam 80-87% (over-fits).  With 15% label
noise: tanh 100 epochs 78% vs the clean labels, ReLU 74%.  So our default
(``DEFAULT_NET``) keeps the thesis's depth and width and uses tanh hidden units,
Xavier init, Adam (lr 1e-3, weight decay 1e-3), mini-batches of 64, 100 epochs.
Every setting is a flag of ``polaris train``.

Weights travel as plain JSON lists (``weights_to_json``), never torch.save/pickle;
``forward_np`` evaluates them with numpy, so the policy file needs no torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class NetConfig:
    hidden: int = 20
    width: int = 18
    activation: str = "tanh"  # hidden units: relu | sigmoid | tanh
    optimizer: str = "adam"  # adam | sgd
    lr: float = 1e-3
    batch: int = 64
    epochs: int = 100
    weight_decay: float = 1e-3
    init: str = "he"  # he (Kaiming for relu, Xavier otherwise) | torch (PyTorch default)


THESIS_NET = NetConfig(activation="sigmoid", optimizer="sgd", lr=0.1, batch=20_000,
                       epochs=10_000, weight_decay=0.0, init="torch")
DEFAULT_NET = NetConfig()


def _act(name: str) -> Any:
    import torch.nn as nn

    try:
        return {"relu": nn.ReLU, "sigmoid": nn.Sigmoid, "tanh": nn.Tanh}[name]()
    except KeyError:
        from polaris_cli.errors import ParameterError

        raise ParameterError(f"--net-activation {name!r}: choose relu, sigmoid or tanh") from None


def build(cfg: NetConfig, n_in: int = 9) -> Any:
    """9 -> width x hidden -> 1 logits (the sigmoid is applied in the loss / at use)."""
    import torch.nn as nn

    layers: list[Any] = []
    d = n_in
    for _ in range(cfg.hidden):
        layers += [nn.Linear(d, cfg.width), _act(cfg.activation)]
        d = cfg.width
    layers.append(nn.Linear(d, 1))
    seq = nn.Sequential(*layers)
    if cfg.init == "he":
        for m in seq:
            if isinstance(m, nn.Linear):
                gain = "relu" if cfg.activation == "relu" else "linear"
                nn.init.kaiming_normal_(m.weight, nonlinearity=gain)
                if cfg.activation != "relu":
                    nn.init.xavier_normal_(m.weight)
                nn.init.zeros_(m.bias)
    return seq


def train(x: np.ndarray, y: np.ndarray, cfg: NetConfig, seed: int) -> tuple[Any, list[float]]:
    """Fit the net with binary cross-entropy; deterministic for a seed (1 CPU thread)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        g = torch.Generator().manual_seed(int(seed) & 0x7FFFFFFF)
        torch.manual_seed(int(seed) & 0x7FFFFFFF)
        net = build(cfg, x.shape[1]).double()
        xt = torch.as_tensor(x, dtype=torch.float64)
        yt = torch.as_tensor(y, dtype=torch.float64).reshape(-1, 1)
        if cfg.optimizer == "adam":
            opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        elif cfg.optimizer == "sgd":
            opt = torch.optim.SGD(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        else:
            from polaris_cli.errors import ParameterError

            raise ParameterError(f"--net-optimizer {cfg.optimizer!r}: choose adam or sgd")
        loss_fn = torch.nn.BCEWithLogitsLoss()
        n = len(xt)
        losses = []
        if n == 0:
            return net, losses
        for _ in range(cfg.epochs):
            perm = torch.randperm(n, generator=g)
            total = 0.0
            for s in range(0, n, cfg.batch):
                idx = perm[s:s + cfg.batch]
                opt.zero_grad()
                loss = loss_fn(net(xt[idx]), yt[idx])
                loss.backward()
                opt.step()
                total += loss.item() * len(idx)
            losses.append(total / n)
        return net, losses
    finally:
        torch.set_num_threads(threads)


def weights_to_json(net: Any, cfg: NetConfig) -> dict[str, Any]:
    import torch.nn as nn

    lin = [m for m in net if isinstance(m, nn.Linear)]
    return {"activation": cfg.activation, "output": "sigmoid",
            "layers": [{"w": m.weight.detach().cpu().numpy().tolist(),
                        "b": m.bias.detach().cpu().numpy().tolist()} for m in lin]}


def forward_np(weights: dict[str, Any], x: np.ndarray) -> np.ndarray:
    """P(recovered) for rows of ``x`` from JSON weights, numpy only."""
    act = {"relu": lambda v: np.maximum(v, 0.0), "sigmoid": lambda v: 1 / (1 + np.exp(-v)),
           "tanh": np.tanh}[weights["activation"]]
    h = np.atleast_2d(np.asarray(x, float))
    layers = weights["layers"]
    for i, layer in enumerate(layers):
        h = h @ np.asarray(layer["w"], float).T + np.asarray(layer["b"], float)
        if i < len(layers) - 1:
            h = act(h)
    return (1.0 / (1.0 + np.exp(-h[:, 0])))
