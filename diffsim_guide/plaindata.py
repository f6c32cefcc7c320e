"""Files of plain data: numpy arrays and JSON in one ``.npz``, never a pickle.

Loading a pickle runs whatever code its author put in it, so files that users share (recorded
fidelity cases, for one) are written here instead as an ``.npz`` read with
``allow_pickle=False``: a JSON tree (``__tree__``) whose leaves are numbers, strings, arrays
(stored beside it by key), MuJoCo models (their MJB bytes) and dataclasses of this project's
own packages (rebuilt by name: only classes defined in ``diffsim_guide`` and ``eval.tasks``,
and only dataclasses, so a file can name nothing else to construct).

    save(path, {"scene": scene, "actions": np.zeros((16, 7))})
    obj = load(path)
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import zipfile
from pathlib import Path

import numpy as np

TRUSTED_MODULES = ("diffsim_guide.", "eval.tasks.")  # whose dataclasses a file may name
FORMAT = "diffsim-guide plain data 1"


class NotPlainData(ValueError):
    """A file that is not a plain-data file, or names what it may not."""


def _encode(value, arrays: dict):
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return value if isinstance(value, int) or np.isfinite(value) else {"__float__": repr(float(value))}
    if isinstance(value, np.generic):
        return _encode(value.item(), arrays)
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            raise NotPlainData("an array of Python objects is not plain data")
        key = f"a{len(arrays)}"
        arrays[key] = value
        return {"__array__": key}
    if type(value).__name__ == "MjModel" and type(value).__module__.startswith("mujoco"):
        import mujoco

        buf = np.empty(mujoco.mj_sizeModel(value), np.uint8)
        mujoco.mj_saveModel(value, None, buf)
        return {"__mjmodel__": _encode(buf, arrays)}
    if isinstance(value, tuple):
        return {"__tuple__": [_encode(v, arrays) for v in value]}
    if isinstance(value, list):
        return [_encode(v, arrays) for v in value]
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise NotPlainData("dictionary keys must be strings")
        if any(k.startswith("__") for k in value):
            raise NotPlainData("dictionary keys may not start with '__'")
        return {k: _encode(v, arrays) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        cls = type(value)
        name = f"{cls.__module__}.{cls.__qualname__}"
        if not name.startswith(TRUSTED_MODULES):
            raise NotPlainData(f"{name} is not a dataclass of this project")
        # a dataclass's fields by name
        return {"__dataclass__": name, "fields": {f.name: _encode(getattr(value, f.name), arrays)
                                                  for f in dataclasses.fields(value)}}
    raise NotPlainData(f"a {type(value).__name__} is not plain data")


def _dataclass(name: str, path):
    module, _, qualname = name.rpartition(".")
    if not name.startswith(TRUSTED_MODULES) or not module or "." in qualname:
        raise NotPlainData(f"{path} names {name!r}, which is not a dataclass of this project")
    try:  # a class of this project's, by name
        cls = getattr(importlib.import_module(module), qualname)
    except (ImportError, AttributeError):
        raise NotPlainData(f"{path} names {name!r}, which this version does not define") from None
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise NotPlainData(f"{path} names {name!r}, which is not a dataclass")
    return cls


def _decode(node, arrays, path):
    if isinstance(node, list):
        return [_decode(v, arrays, path) for v in node]
    if not isinstance(node, dict):
        return node
    if "__array__" in node:
        key = node["__array__"]
        if key not in arrays:
            raise NotPlainData(f"{path} refers to an array {key!r} it does not hold")
        return arrays[key]
    if "__float__" in node:
        return float(node["__float__"])
    if "__tuple__" in node:
        return tuple(_decode(v, arrays, path) for v in node["__tuple__"])
    if "__mjmodel__" in node:
        import mujoco

        buf = _decode(node["__mjmodel__"], arrays, path)
        try:
            return mujoco.MjModel.from_binary_path("model.mjb", {"model.mjb": buf.tobytes()})
        except (ValueError, RuntimeError) as e:
            raise NotPlainData(f"{path} holds a MuJoCo model that does not load ({e})") from None
    if "__dataclass__" in node:
        cls = _dataclass(node["__dataclass__"], path)
        fields = {k: _decode(v, arrays, path) for k, v in node.get("fields", {}).items()}
        try:
            return cls(**fields)
        except TypeError as e:
            raise NotPlainData(f"{path}: {node['__dataclass__']} does not take these fields ({e})") from None
    return {k: _decode(v, arrays, path) for k, v in node.items()}


def save(path, obj) -> None:
    """Write ``obj`` (plain data, see the module's docstring) to ``path`` (an ``.npz``), atomically."""
    path = Path(path)
    arrays: dict = {}
    tree = json.dumps({"format": FORMAT, "value": _encode(obj, arrays)})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, __tree__=np.frombuffer(tree.encode(), np.uint8), **arrays)
    tmp.replace(path)


def load(path):
    """What ``save`` wrote at ``path``; refused with one line if it is anything else."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no file at {path}" if not path.exists() else f"{path} is a directory, not a file")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as e:
        raise NotPlainData(f"{path} is not a plain-data .npz ({type(e).__name__}: {str(e)[:80]})") from None
    if "__tree__" not in arrays:
        raise NotPlainData(f"{path} is an .npz without the plain-data tree (not written by diffsim-guide)")
    try:
        tree = json.loads(arrays.pop("__tree__").tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise NotPlainData(f"{path} has a corrupt plain-data tree ({e})") from None
    if not isinstance(tree, dict) or tree.get("format") != FORMAT:
        raise NotPlainData(f"{path} is not in the format {FORMAT!r}")
    return _decode(tree.get("value"), arrays, path)
