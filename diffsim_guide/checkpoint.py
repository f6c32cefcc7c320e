"""Checkpoints of the policy and the world model: one format, one loader, one refusal.

A checkpoint is ``torch.save`` of ``{"kind", "config", "state_dict", ...extra}``: the model's
configuration dataclass travels with its weights (and its normalizers, which are buffers),
so a loaded checkpoint is self-contained. Everything in it is plain data (tensors, numbers,
strings, lists and dicts), read back with ``torch.load(weights_only=True)``: loading a file
never runs code from it. ``load`` refuses, with one clear line, a file that is not a
checkpoint, one that holds Python objects (``convert`` rewrites a trusted one as plain data),
a checkpoint of another kind, one with non-finite weights, and one whose configuration
differs from what the caller expects (naming the fields that differ).
"""

from __future__ import annotations

import dataclasses
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from diffsim_guide import jsonio
from diffsim_guide.plots import training_curves


class IncompatibleCheckpoint(ValueError):
    """A file that is not the checkpoint asked for, or one with another configuration."""


def config_diff(expected, actual, fields=None) -> dict:
    """{field: (expected, actual)} for the ``fields`` (default: all) of two config dataclasses
    that differ; a field of ``expected`` that is None is not compared."""
    names = fields or [f.name for f in dataclasses.fields(actual)]
    return {f: (getattr(expected, f), getattr(actual, f)) for f in names  # the configuration's fields by name
            if getattr(expected, f) is not None and getattr(expected, f) != getattr(actual, f)}


def save(path, kind: str, model: torch.nn.Module, extra: dict | None = None) -> None:
    """Write ``model`` (which has a dataclass ``config``) as a checkpoint of ``kind``; atomic."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    config: Any = model.config  # the model's dataclass (nn.Module's attributes are untyped)
    torch.save({"kind": kind, "config": dataclasses.asdict(config), "state_dict": model.state_dict(),
                **(extra or {})}, tmp)
    tmp.replace(path)


def load_plain(path, map_location="cpu", what: str = "checkpoint"):
    """``torch.load`` of plain data only (``weights_only=True``: tensors, numbers, strings,
    lists, tuples and dicts). A file that holds any other Python object is refused before any
    of its code can run, with the command that converts a trusted one."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no {what} at {path}")
    if path.is_dir():
        raise IncompatibleCheckpoint(f"{path} is a directory, not a {what}")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        if "GLOBAL" in str(e) or "global" in str(e):  # torch's words for a class or function the file names
            named = re.search(r"GLOBAL (\S+)", str(e))
            raise IncompatibleCheckpoint(
                f"{path} names a Python object ({named.group(1) if named else 'a class or function'}), not only weights "
                f"and data, and is not loaded (it could run code); if you trust it: diffsim-guide convert-checkpoint "
                f"--trust {path} --out NEW.pt") from None
        raise IncompatibleCheckpoint(f"{path} is not a torch {what} (UnpicklingError: {str(e)[:80]})") from None
    except (zipfile.BadZipFile, EOFError, RuntimeError, OSError, ValueError, AttributeError, TypeError) as e:
        raise IncompatibleCheckpoint(f"{path} is not a torch {what} ({type(e).__name__}: {str(e)[:80]})") from None


def read(path, kind: str) -> dict:
    """The checkpoint dictionary at ``path``, refused unless it is a checkpoint of ``kind``."""
    ckpt = load_plain(path)
    if not isinstance(ckpt, dict) or ckpt.get("kind") != kind:
        found = ckpt.get("kind") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise IncompatibleCheckpoint(f"{path} is not a {kind.replace('_', ' ')} checkpoint (kind={found!r})")
    return ckpt


def load(path, kind: str, model_cls, config_cls, expect=None, fields=None, task: str | None = None, **overrides):
    """(model, checkpoint dict): the model of ``kind`` at ``path`` with its weights, in eval
    mode. ``overrides`` replace configuration fields that do not change the weights' meaning
    (a sampler); ``expect`` (a config, or a dict of fields) is compared on ``fields``; ``task``:
    refused when the checkpoint records another task (one written before checkpoints recorded
    their task is not checked)."""
    ckpt = read(path, kind)
    trained_for = ckpt.get("task")
    if task is not None and isinstance(trained_for, str) and trained_for != task:
        raise IncompatibleCheckpoint(f"{path} was trained for the {trained_for} task, not {task}: give a {task} "
                                     f"checkpoint, or --task {trained_for}")
    cfg = config_cls(**{**ckpt["config"], **overrides})
    if expect is not None:
        if isinstance(expect, dict):
            expect = dataclasses.replace(cfg, **expect)
        diff = config_diff(expect, cfg, fields)
        if diff:
            lines = ", ".join(f"{k}: expected {a!r}, checkpoint has {b!r}" for k, (a, b) in diff.items())
            raise IncompatibleCheckpoint(f"{path} was trained with another configuration: {lines}")
    bad = [k for k, v in ckpt["state_dict"].items() if torch.is_tensor(v) and v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise IncompatibleCheckpoint(f"{path} has non-finite weights ({len(bad)} tensors, first {bad[0]!r}): "
                                     "its training diverged")
    try:
        model = model_cls(cfg)
        model.load_state_dict(ckpt["state_dict"])
    except (RuntimeError, TypeError, ValueError) as e:  # weights of another shape than the config builds
        first = str(e).strip().splitlines()
        detail = next((line.strip() for line in first if "size mismatch" in line or "Missing" in line or "Unexpected" in line),
                      first[0] if first else type(e).__name__)
        raise IncompatibleCheckpoint(f"{path}: its weights do not fit the model its configuration describes "
                                     f"({detail[:160]})") from None
    return model.eval(), ckpt


def plain(value):
    """``value`` as the plain data ``load_plain`` reads: dataclasses and mappings as dicts,
    numpy arrays as tensors, numpy scalars as Python numbers; anything else is refused."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}  # a dataclass's fields by name
    if isinstance(value, dict):
        return {(k if isinstance(k, (str, int)) else str(k)): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(plain(v) for v in value)
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str, torch.Tensor)):
        return value
    raise IncompatibleCheckpoint(f"cannot store a {type(value).__name__} as plain data")


def convert(src, dst) -> dict:
    """Rewrite the checkpoint at ``src``, which the caller trusts (it is unpickled in full,
    which may run its code), as plain data at ``dst``; checked by reading ``dst`` back as
    plain data. Returns ``{"kind", "keys"}``."""
    src, dst = Path(src), Path(dst)
    if not src.is_file():
        raise FileNotFoundError(f"no checkpoint at {src}")
    if dst.resolve() == src.resolve():
        raise ValueError("--out must differ from the file converted (the original is kept)")
    try:
        ckpt = torch.load(src, map_location="cpu", weights_only=False)  # the caller said it trusts src
    except (pickle.UnpicklingError, zipfile.BadZipFile, EOFError, RuntimeError, OSError, ValueError,
            AttributeError, ModuleNotFoundError) as e:
        raise IncompatibleCheckpoint(f"{src} is not a torch checkpoint ({type(e).__name__}: {str(e)[:80]})") from None
    if not isinstance(ckpt, dict):
        raise IncompatibleCheckpoint(f"{src} is not a checkpoint dictionary (a {type(ckpt).__name__})")
    out = plain(ckpt)
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_suffix(dst.suffix + ".tmp")
    torch.save(out, tmp)
    load_plain(tmp)
    tmp.replace(dst)
    return {"kind": out.get("kind"), "keys": sorted(out)}


def load_policy(path, expect=None, task: str | None = None, **overrides):
    """The diffusion policy at ``path``; ``expect`` (a PolicyConfig or a dict) is compared on
    the fields that change the weights' meaning, ``task`` with the task it records."""
    from diffsim_guide.policy.diffusion import DiffusionPolicy, PolicyConfig

    return load(path, "diffusion_policy", DiffusionPolicy, PolicyConfig, expect, PolicyConfig.ARCH_FIELDS, task=task,
                **overrides)[0]


def load_world_model(path, expect=None, task: str | None = None, **fields):
    """The world model at ``path``; ``expect`` (a WorldModelConfig) or keyword fields (for
    example ``state_dim=..., action_dim=...``) are compared with its configuration, ``task``
    with the task it records."""
    from learned_wm import WorldModel, WorldModelConfig

    return load(path, "world_model", WorldModel, WorldModelConfig, expect if expect is not None else (fields or None),
                task=task)[0]


def sha256(path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_trained(out, kind: str, model: torch.nn.Module, report: dict, history: dict, title: str, extra: dict | None = None) -> None:
    """What every training run writes: ``out`` (the checkpoint), ``<out>.train.json`` (the
    report and the loss history) and ``<out>.loss.png`` (its curves)."""
    out = Path(out)
    save(out, kind, model, extra)
    out.with_suffix(".train.json").write_text(jsonio.dumps({**report, "history": history}, indent=1))
    training_curves(history, out.with_suffix(".loss.png"), title)
