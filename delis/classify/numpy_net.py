"""PointNet inference in numpy: the bundled model classifies without importing torch.

:class:`NumpyPointNet` runs the matrix products of :class:`delis.classify.fast.FastPointNet` (batch
norms folded, the input and feature transforms folded into the next layer, bias and ReLU after
the max-pool) with numpy, on arrays exported from a trained checkpoint. Importing torch costs
about 2 s, more than a shell loop's whole scan; with the exported arrays beside the bundled
checkpoint (``delis/classify/weights/delis_pointnet.npz``, made by ``python
scripts/build/export_numpy_model.py``), ``delis run`` and ``delis classify`` never import it. The
logits equal the torch ones to float32 rounding (tested); a checkpoint without an export, or
whose export was made from other bytes (the SHA-256 of the ``.pt`` is recorded), goes through
torch as before.

BLAS runs on one thread during a call (threadpoolctl, which scikit-learn brings), as torch does
in delis, so that the last bits do not depend on the machine's core count.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

#: the arrays of one folded layer list: "<name>.<i>.w" (in, out) and "<name>.<i>.b" (out,)
_GROUPS = ("mlp1", "mlp2", "head", "in_tnet.mlp", "in_tnet.fc", "feat_tnet.mlp", "feat_tnet.fc")


_CONTROLLER = None


def _bias_relu(x: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.maximum(x + b, 0)`` in place on a fresh product ``x`` (m, w) float32, in one pass
    (``delis._native.bias_relu``: numpy's float32 sum and maximum, to the bit; numpy makes two
    new arrays)."""
    from .._native import bias_relu

    bias_relu(x, b)
    return x


def _max_pool(x: np.ndarray, groups: int) -> np.ndarray:
    """``x.reshape(groups, -1, w).max(1)`` of a product x (groups * n, w) float32
    (``delis._native.max_pool``: numpy reduces over the middle axis one element at a time)."""
    from .._native import max_pool

    out = np.empty((groups, x.shape[1]), np.float32)
    max_pool(x, groups, out)
    return out


def _one_blas_thread():
    """A context in which BLAS runs on one thread (threadpoolctl; its search for the loaded
    libraries is done once, not per call)."""
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")


def sha256_of(path: str | os.PathLike) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def made_from(info: dict, checkpoint_path: str | os.PathLike) -> bool:
    """Whether an export's meta ``info`` records the SHA-256 of the checkpoint's bytes."""
    return info.get("source_sha256") == sha256_of(checkpoint_path)


def bundled_export_ok() -> bool:
    """Whether the bundled checkpoint's export is there and made from it (its meta alone is read)."""
    from .checkpoint import BUNDLED_MODEL

    npz = BUNDLED_MODEL.with_suffix(".npz")
    if not npz.exists():
        return False
    try:
        with np.load(npz, allow_pickle=False) as z:
            return made_from(json.loads(str(z["meta"])), BUNDLED_MODEL)
    except (OSError, ValueError, KeyError):
        return False


def export_arrays(fast) -> dict[str, np.ndarray]:
    """The float32 arrays of a :class:`delis.classify.fast.FastPointNet`."""
    out: dict[str, np.ndarray] = {}

    def put(name, layers):
        for i, (w, b) in enumerate(layers):
            out[f"{name}.{i}.w"] = w.numpy().astype(np.float32)
            out[f"{name}.{i}.b"] = b.numpy().astype(np.float32)

    put("mlp1", fast.mlp1)
    put("mlp2", fast.mlp2)
    put("head", fast.head)
    for name, t in (("in_tnet", fast.in_tnet), ("feat_tnet", fast.feat_tnet)):
        if t is not None:
            put(f"{name}.mlp", t.mlp)
            put(f"{name}.fc", t.fc)
            out[f"{name}.out_w"] = t.out_w.numpy().astype(np.float32)
            out[f"{name}.out_b"] = t.out_b.numpy().astype(np.float32)
    if fast.extent_scale is not None:
        out["extent_scale"] = fast.extent_scale.numpy().astype(np.float32)
    if fast.context_scale is not None:
        out["context_scale"] = fast.context_scale.numpy().astype(np.float32)
    return out


def save_export(path: str | os.PathLike, checkpoint_path: str | os.PathLike) -> None:
    """Export the checkpoint at ``checkpoint_path`` (imports torch) to ``path`` (.npz)."""
    from ..io.writers import atomic_write
    from .checkpoint import load_checkpoint
    from .fast import FastPointNet

    model, ckpt = load_checkpoint(checkpoint_path)
    arrays = export_arrays(FastPointNet(model))
    meta = {"classes": list(ckpt["classes"]), "n_points": int(ckpt["n_points"]), "model": model.cfg.to_dict(),
            "meta": ckpt.get("meta", {}), "source_sha256": sha256_of(checkpoint_path),
            "source": os.path.basename(os.fspath(checkpoint_path))}
    blob = np.array(json.dumps(meta, default=str))
    atomic_write(Path(path), lambda f: np.savez_compressed(f, meta=blob, **arrays), overwrite=True)


class NumpyPointNet:
    """Inference-only PointNet from exported arrays. ``NumpyPointNet.load(npz)``; attributes
    classes, n_points, cfg (the model settings dict), meta (the checkpoint's meta), n_context."""

    def __init__(self, arrays: dict, info: dict, chunk: int = 32):
        self.a = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in arrays.items()}
        self.info = info
        self.classes = tuple(info["classes"])
        self.n_points = int(info["n_points"])
        self.cfg = dict(info["model"])
        self.meta = dict(info.get("meta", {}))
        self.n_context = int(self.cfg.get("context_features", 0) or 0)
        self.chunk = int(chunk)
        self.layers = {g: self._layers(g) for g in _GROUPS}

    @classmethod
    def load(cls, path: str | os.PathLike, checkpoint_path: str | os.PathLike | None = None):
        """The export at ``path``; None when it is missing or, with ``checkpoint_path``, was made
        from another file than that checkpoint."""
        path = Path(path)
        if not path.exists():
            return None
        with np.load(path, allow_pickle=False) as z:
            info = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in z.files if k != "meta"}
        if checkpoint_path is not None and not made_from(info, checkpoint_path):
            return None
        return cls(arrays, info)

    def _layers(self, name: str) -> list[tuple[np.ndarray, np.ndarray]]:
        out, i = [], 0
        while f"{name}.{i}.w" in self.a:
            out.append((self.a[f"{name}.{i}.w"], self.a[f"{name}.{i}.b"]))
            i += 1
        return out

    def _tnet(self, name: str, h: np.ndarray, B: int, N: int) -> np.ndarray:
        mlp = self.layers[f"{name}.mlp"]
        for w, b in mlp[:-1]:
            h = _bias_relu(h @ w, b)
        w, b = mlp[-1]
        g = _bias_relu(_max_pool(h @ w, B), b)
        for w, b in self.layers[f"{name}.fc"]:
            g = _bias_relu(g @ w, b)
        k = int(round(np.sqrt(self.a[f"{name}.out_b"].shape[0])))
        return (g @ self.a[f"{name}.out_w"] + self.a[f"{name}.out_b"]).reshape(B, k, k)

    def _chunk(self, x: np.ndarray, e: np.ndarray | None, c: np.ndarray | None) -> np.ndarray:
        B, N, _ = x.shape
        x2 = x.reshape(B * N, 3)
        (w1, b1), *rest1 = self.layers["mlp1"]
        if "in_tnet.out_w" in self.a:
            A = self._tnet("in_tnet", x2, B, N)
            f = _bias_relu(np.matmul(x, A @ w1).reshape(B * N, -1), b1)
        else:
            f = _bias_relu(x2 @ w1, b1)
        for w, b in rest1:
            f = _bias_relu(f @ w, b)
        (w1, b1), *rest2 = self.layers["mlp2"]
        if "feat_tnet.out_w" in self.a:
            A = self._tnet("feat_tnet", f, B, N)
            h = _bias_relu(np.matmul(f.reshape(B, N, -1), A @ w1).reshape(B * N, -1), b1)
        else:
            h = _bias_relu(f @ w1, b1)
        for w, b in rest2[:-1]:
            h = _bias_relu(h @ w, b)
        w, b = rest2[-1]
        g = _bias_relu(_max_pool(h @ w, B), b)
        parts = [g]
        if "extent_scale" in self.a:
            if e is None:
                raise ValueError("this model takes extent features: pass extent (B, 4)")
            parts.append(e * self.a["extent_scale"])
        if "context_scale" in self.a:
            n = len(self.a["context_scale"])
            if c is None:
                c = np.zeros((B, n), np.float32)
            elif c.shape != (B, n):
                raise ValueError(f"this model takes {n} context features per cluster: got {tuple(c.shape)}")
            parts.append(c * self.a["context_scale"])
        g = np.concatenate(parts, 1) if len(parts) > 1 else g
        head = self.layers["head"]
        for j, (w, b) in enumerate(head):
            g = g @ w + b
            if j < len(head) - 1:
                g = np.maximum(g, 0)
        return g

    def __call__(self, points: np.ndarray, extent: np.ndarray | None = None,
                 context: np.ndarray | None = None) -> np.ndarray:
        """Logits (K, C) float32 for points (K, N, 3), extent (K, 4) and context (K, C) (None: missing)."""
        x = np.ascontiguousarray(points, dtype=np.float32)
        e = None if extent is None else np.asarray(extent, np.float32)
        c = None if context is None else np.asarray(context, np.float32)
        if len(x) == 0:
            return np.zeros((0, len(self.classes)), np.float32)
        with _one_blas_thread():
            parts = [self._chunk(x[s:s + self.chunk], None if e is None else e[s:s + self.chunk],
                                 None if c is None else c[s:s + self.chunk]) for s in range(0, len(x), self.chunk)]
        return np.concatenate(parts) if len(parts) > 1 else parts[0]
