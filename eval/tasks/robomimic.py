"""Demonstrations in robomimic's HDF5 layout, written and read.

    data                      attrs: total (int), env_args (JSON)
    data/demo_N               attrs: num_samples, model_file (MJCF XML); ours add mode, seed, params
        actions   [T, 7]      the executed actions (replaying them reproduces the states)
        expert_actions [T, 7] ours, only where the executed actions were perturbed (DART): the
                              expert's own action at each state, which the policy learns
        states    [T, S]      robosuite's flattened MjSim state before each action
        rewards   [T]
        dones     [T]
        obs/<key> [T, ...]    low-dim observations before each action
    mask/train, mask/valid    demo names (bytes)

The reader takes a real robomimic low-dim file as well as ours. Everything here is told the
task's state layout (``((observation key, size), ...)``, concatenated into the state vector).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


def state_from_obs(obs: dict, layout) -> np.ndarray:
    """Concatenate an observation dict (entries [..., n]) into state vectors by ``layout``."""
    parts = []
    for key, n in layout:
        v = np.asarray(obs[key], dtype=np.float64)
        if v.shape[-1] != n:
            raise ValueError(f"observation {key!r} has {v.shape[-1]} entries, expected {n}")
        parts.append(v)
    return np.concatenate(parts, -1)


def layout_slices(layout) -> dict[str, slice]:
    """Each observation key's slice of the state vector."""
    out, i = {}, 0
    for key, n in layout:
        out[key] = slice(i, i + n)
        i += n
    return out


def layout_entries(layout, parts) -> tuple[int, ...]:
    """The state vector's indices of ``parts``: ((key, a slice of that key's entries, or None
    for all of them), ...), in order."""
    dim, slices = sum(n for _, n in layout), layout_slices(layout)
    return tuple(i for key, part in parts for i in range(dim)[slices[key]][part or slice(None)])


ROBOT_LAYOUT: tuple[tuple[str, int], ...] = (  # robomimic's low-dim robot keys, then the arm's joint state
    ("robot0_eef_pos", 3),
    ("robot0_eef_quat", 4),  # (x, y, z, w), as robosuite gives it
    ("robot0_gripper_qpos", 2),
    ("robot0_joint_pos", 7),
    ("robot0_joint_vel", 7),
)


def low_dim_layout(object_size: int) -> tuple[tuple[str, int], ...]:
    """The state layout of a one-object task: robomimic's ``object`` entry (the object's position
    and quaternion first, then its pose relative to the hand) and ``ROBOT_LAYOUT``."""
    return (("object", object_size),) + ROBOT_LAYOUT


def world_model_entries(layout) -> tuple[int, ...]:
    """The entries a learned world model predicts: the object's pose, the eef position, the
    fingers, the joint state. The object's pose relative to the hand and the eef quaternion
    (whose sign flips between equivalent values) are derived quantities that no signal reads:
    the model holds them at their start."""
    return layout_entries(layout, (("object", slice(0, 7)), ("robot0_eef_pos", None), ("robot0_gripper_qpos", None),
                                   ("robot0_joint_pos", None), ("robot0_joint_vel", None)))


@dataclass
class Episode:
    """One demonstration. Arrays are indexed by step; ``obs[k][t]`` precedes ``actions[t]``."""

    obs: dict[str, np.ndarray]
    actions: np.ndarray
    states: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    model_file: str = ""
    attrs: dict = field(default_factory=dict)
    expert_actions: np.ndarray | None = None  # the expert's labels where ``actions`` were perturbed

    @property
    def num_samples(self) -> int:
        return len(self.actions)

    @property
    def labels(self) -> np.ndarray:
        """The actions a policy should learn: the expert's where they differ from the executed."""
        return self.actions if self.expert_actions is None else self.expert_actions

    def state_vectors(self, layout) -> np.ndarray:
        """``[T, D]`` state vectors in the task's ``layout``, the one every dynamics backend uses."""
        return state_from_obs(self.obs, layout)


def write_dataset(path, episodes: list[Episode], env_args: dict, valid_fraction: float = 0.1, seed: int = 0) -> None:
    """Write ``episodes`` as ``data/demo_0..`` with a seeded train/valid split."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        total = 0
        for i, ep in enumerate(episodes):
            g = data.create_group(f"demo_{i}")
            g.attrs["num_samples"] = ep.num_samples
            g.attrs["model_file"] = ep.model_file
            for k, v in ep.attrs.items():
                g.attrs[k] = json.dumps(v) if isinstance(v, (dict, list)) else v
            for name in ("actions", "states", "rewards", "dones"):
                g.create_dataset(name, data=getattr(ep, name), compression="gzip", compression_opts=4, shuffle=True)
            if ep.expert_actions is not None:
                g.create_dataset("expert_actions", data=ep.expert_actions, compression="gzip", compression_opts=4, shuffle=True)
            o = g.create_group("obs")
            for k, v in ep.obs.items():  # float32, as robomimic's loaders read them
                o.create_dataset(k, data=np.asarray(v, np.float32), compression="gzip", compression_opts=4, shuffle=True)
            total += ep.num_samples
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps(env_args, default=_jsonable)
        names = np.array([f"demo_{i}" for i in range(len(episodes))], dtype="S")
        rng = np.random.default_rng(seed)
        perm = rng.permutation(len(names))
        n_valid = int(round(valid_fraction * len(names))) if len(names) > 1 else 0
        mask = f.create_group("mask")
        mask.create_dataset("valid", data=np.sort(names[perm[:n_valid]]))
        mask.create_dataset("train", data=np.sort(names[perm[n_valid:]]))
    tmp.replace(path)  # a crash never leaves a half-written file under the real name


def _jsonable(o):
    return o.tolist() if hasattr(o, "tolist") else str(o)


def _demo_key(name: str) -> int:
    return int(name.split("_")[-1])


def read_dataset(path, layout, split: str | None = None, keys=None) -> tuple[list[Episode], dict]:
    """Read demonstrations (ours or robomimic's). ``split``: None (all), 'train' or 'valid'.

    Returns (episodes, env_args). Missing observation keys of the state layout raise a
    ValueError that lists what the file has.
    """
    import h5py

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no dataset at {path}")
    keys = list(keys or [k for k, _ in layout])
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise ValueError(f"{path} is not an HDF5 file ({e}); give a robomimic dataset or an exported .npz") from None
    with f:
        if "data" not in f:
            raise ValueError(f"{path} is not a robomimic dataset: no 'data' group")
        data = f["data"]
        names = sorted(data.keys(), key=_demo_key)
        if split is not None:
            if "mask" not in f or split not in f["mask"]:
                raise ValueError(f"{path} has no mask/{split}")
            chosen = {n.decode() if isinstance(n, bytes) else n for n in f["mask"][split][()]}
            names = [n for n in names if n in chosen]
        env_args = json.loads(data.attrs.get("env_args", "{}"))
        out = []
        for n in names:
            g = data[n]
            absent = [k for k in ("obs", "actions") if k not in g]
            if absent:
                raise ValueError(f"{path}:data/{n} has no {' or '.join(absent)} (it has {sorted(g.keys())}): "
                                 "not a robomimic demonstration")
            have = sorted(g["obs"].keys())
            missing = [k for k in keys if k not in have]
            if missing:
                raise ValueError(f"{path}:{n} lacks observation keys {missing}; it has {have}")
            widths = dict(layout)
            wrong = [(k, g["obs"][k].shape[-1], widths[k]) for k in keys
                     if k in widths and g["obs"][k].ndim == 2 and g["obs"][k].shape[-1] != widths[k]]
            if wrong:
                k, have_w, want = wrong[0]
                raise ValueError(f"{path}:{n} observation {k} is {have_w} wide, this task's is {want}: "
                                 "demonstrations of another task? Give that task (--task) or its data (--data)")
            attrs = {}
            for k, v in g.attrs.items():
                if k in ("num_samples", "model_file"):
                    continue
                try:
                    attrs[k] = json.loads(v) if isinstance(v, str) else (v.item() if hasattr(v, "item") else v)
                except json.JSONDecodeError:
                    attrs[k] = v
            T = len(g["actions"])
            out.append(
                Episode(
                    obs={k: g["obs"][k][()] for k in keys},
                    actions=g["actions"][()],
                    states=g["states"][()],
                    rewards=g["rewards"][()] if "rewards" in g else np.zeros(T),
                    dones=g["dones"][()] if "dones" in g else np.zeros(T),
                    model_file=str(g.attrs.get("model_file", "")),
                    attrs=attrs,
                    expert_actions=g["expert_actions"][()] if "expert_actions" in g else None,
                )
            )
    return out, env_args


ACTION_KINDS = ("executed", "expert")  # what a world model learns from, what a policy learns


def _obs_arrays(episodes: list[Episode], obs_keys) -> list[np.ndarray]:
    return [np.concatenate([np.asarray(e.obs[k], np.float64) for k in obs_keys] or [np.zeros((e.num_samples, 0))], -1)
            for e in episodes]


def episode_arrays(episodes: list[Episode], obs_keys, layout) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Per episode: policy observations [T, Do] (``obs_keys`` concatenated), executed actions
    [T, A] and state vectors [T, D] (``layout``)."""
    return (_obs_arrays(episodes, obs_keys), [np.asarray(e.actions, np.float64) for e in episodes],
            [e.state_vectors(layout) for e in episodes])


def export_arrays(path, out, obs_keys, layout) -> None:
    """The training arrays of a dataset as one .npz (no h5py or robosuite needed to read it):
    ``{split}_{obs|actions|expert_actions|states}`` concatenated over episodes, with
    ``{split}_lengths``."""
    arrays = {}
    for split in ("train", "valid"):
        eps, _ = read_dataset(path, layout, split=split)
        obs, act, states = episode_arrays(eps, obs_keys, layout)
        labels = [e.labels for e in eps]
        arrays[f"{split}_lengths"] = np.array([len(a) for a in act], dtype=np.int64)
        for name, parts in (("obs", obs), ("actions", act), ("expert_actions", labels), ("states", states)):
            arrays[f"{split}_{name}"] = np.concatenate(parts).astype(np.float32) if parts else np.zeros((0, 1), np.float32)
    Path(out).parent.mkdir(parents=True, exist_ok=True)  # after the dataset was read: a bad one makes nothing
    np.savez_compressed(out, **arrays)


def _split_arrays(path, split: str, names) -> list[list[np.ndarray]]:
    """Per-episode lists of the .npz arrays ``{split}_{name}``, decompressing only those;
    ``expert_actions`` falls back to ``actions`` in a file without labels."""
    if not Path(path).exists():
        raise FileNotFoundError(f"no dataset at {path}")
    try:
        z = np.load(path)
        if f"{split}_lengths" not in z:
            raise ValueError(f"it has no {split}_lengths array (it has {sorted(z.files)[:8]})")
        lengths = z[f"{split}_lengths"]
    except (ValueError, OSError) as e:
        raise ValueError(f"{path} is not a training-arrays file of 'diffsim-guide arrays' or 'rollouts': {e}") from None
    if len(lengths) == 0:
        return [[] for _ in names]
    if lengths.ndim != 1 or lengths.dtype.kind not in "iu" or (lengths < 1).any():
        raise ValueError(f"{path}: {split}_lengths must be positive episode lengths, one per episode")
    cuts = np.cumsum(lengths)[:-1]
    keys = ["actions" if n == "expert_actions" and f"{split}_expert_actions" not in z else n for n in names]
    out = []
    for k in keys:
        name = f"{split}_{k}"
        if name not in z:
            raise ValueError(f"{path} has no {name} array (it has {sorted(z.files)[:8]})")
        a = z[name]
        if a.ndim != 2 or len(a) != int(lengths.sum()):
            raise ValueError(f"{path}: {name} has shape {list(a.shape)}, expected [{int(lengths.sum())}, D] "
                             f"(the sum of {split}_lengths, rows by features)")
        if a.dtype.kind != "f" or not np.isfinite(a).all():
            bad = int((~np.isfinite(a)).any(1).sum()) if a.dtype.kind == "f" else len(a)
            raise ValueError(f"{path}: {name} holds {bad} row(s) that are not finite numbers: nothing is trained on it")
        out.append(np.split(a, cuts))
    return out


def load_arrays(path, split: str, actions: str = "executed") -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Inverse of ``export_arrays``: per-episode lists (obs, actions, states); ``actions`` picks
    the executed actions or the expert's labels (the same where a file has no labels)."""
    if actions not in ACTION_KINDS:
        raise ValueError(f"actions must be one of {ACTION_KINDS}, got {actions!r}")
    obs, act, states = _split_arrays(path, split, ("obs", "actions" if actions == "executed" else "expert_actions", "states"))
    return obs, act, states


def policy_arrays(path, obs_keys, layout, split: str) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """What a policy trains on, per episode of one dataset (HDF5 or .npz, read once):
    observations, the expert's labels, and each step's clean flag (the executed action was the
    label: every step of a noise-free demonstration)."""
    if str(path).endswith(".npz"):
        obs, executed, labels = _split_arrays(path, split, ("obs", "actions", "expert_actions"))
    else:
        eps, _ = read_dataset(path, layout, split=split)
        obs, executed, labels = _obs_arrays(eps, obs_keys), [e.actions for e in eps], [e.labels for e in eps]
    return obs, labels, [np.all(x == y, axis=1) for x, y in zip(executed, labels)]
