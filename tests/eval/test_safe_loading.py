"""No file runs code when loaded: crafted checkpoints, training states and fidelity-case files
that would create a marker file when unpickled are refused with one line (exit 2), and the
marker never appears. Trusted old checkpoints are converted once by ``convert-checkpoint``."""

import lzma
import os
import pickle

import numpy as np
import pytest
import torch

from diffsim_guide import plaindata
from diffsim_guide.checkpoint import IncompatibleCheckpoint, load_policy, load_world_model, read
from eval.cli import main


class _Payload:
    """Unpickling this calls ``os.system`` (what a hostile checkpoint does)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def _refused(capsys, argv, message):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert message in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err


@pytest.fixture
def crafted(toy_run, tmp_path):
    """A real toy checkpoint with a payload inside, and the marker the payload would create."""
    marker = tmp_path / "MARKER"
    ckpt = torch.load(toy_run / "policy.pt", weights_only=True)
    ckpt["note"] = _Payload(marker)
    path = tmp_path / "crafted.pt"
    torch.save(ckpt, path)
    return path, marker


def test_the_shipped_and_trained_checkpoints_load_as_plain_data(toy_run):
    assert read(toy_run / "policy.pt", "diffusion_policy")["kind"] == "diffusion_policy"
    load_world_model(toy_run / "wm.pt")


@pytest.mark.parametrize("option", ["--policy", "--wm"])
def test_a_crafted_checkpoint_runs_nothing(toy_run, crafted, tmp_path, capsys, option):
    path, marker = crafted
    argv = ["eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm", str(toy_run / "wm.pt"),
            "--episodes", "1", "--methods", "base", "guided-learned", "--out", str(tmp_path / "out")]
    argv[argv.index(option) + 1] = str(path)
    _refused(capsys, argv, "names a Python object")
    assert not marker.exists()
    assert not (tmp_path / "out" / "episodes.jsonl").exists()


def test_a_crafted_training_state_runs_nothing_on_resume(toy_run, tmp_path, capsys):
    marker = tmp_path / "MARKER"
    out = tmp_path / "p.pt"
    torch.save({"policy": _Payload(marker)}, tmp_path / "p.last.pt")
    _refused(capsys, ["train-policy", "--task", "toy", "--data", str(toy_run / "toy.npz"), "--out", str(out),
                      "--denoiser", "mlp", "--steps", "2", "--resume"], "names a Python object")
    assert not marker.exists()


def test_a_crafted_cases_file_runs_nothing(tmp_path, capsys):
    marker = tmp_path / "MARKER"
    old = tmp_path / "cases.pkl.xz"
    with lzma.open(old, "wb") as f:
        pickle.dump({"models": [], "cases": [_Payload(marker)]}, f)
    _refused(capsys, ["check-sim", "--task", "toy", "--cases", str(old)], "pickled cases file")
    assert not marker.exists()
    # a plain-data file may name only this project's dataclasses, never a function to call
    evil = tmp_path / "evil.npz"
    tree = '{"format": "%s", "value": {"__dataclass__": "os.system", "fields": {}}}' % plaindata.FORMAT
    np.savez(evil, __tree__=np.frombuffer(tree.encode(), np.uint8))
    _refused(capsys, ["check-sim", "--task", "toy", "--cases", str(evil)], "not a dataclass of this project")
    for junk, message in ((b"", "is not a plain-data .npz"), (b"PK\x03\x04 broken", "is not a plain-data .npz")):
        (tmp_path / "junk.npz").write_bytes(junk)
        _refused(capsys, ["check-sim", "--task", "toy", "--cases", str(tmp_path / "junk.npz")], message)


def test_plain_data_round_trips_a_scene(toy_run, tmp_path):
    from eval.tasks.toy.task import ToyTask

    env = ToyTask().make_env()
    env.reset(3)
    scene = env.scene()
    obj = {"scene": scene, "t": (1, 2.5, float("nan")), "x": np.arange(6.0).reshape(2, 3), "none": None}
    plaindata.save(tmp_path / "s.npz", obj)
    back = plaindata.load(tmp_path / "s.npz")
    assert back["t"][:2] == (1, 2.5) and np.isnan(back["t"][2])
    np.testing.assert_array_equal(back["x"], obj["x"])
    assert type(back["scene"].observe) is type(scene.observe)
    assert back["scene"].model.nq == scene.model.nq and back["scene"].substeps == scene.substeps
    np.testing.assert_array_equal(back["scene"].model.body_mass, scene.model.body_mass)
    with pytest.raises(plaindata.NotPlainData, match="not plain data"):
        plaindata.save(tmp_path / "o.npz", {"f": open})


def test_an_old_checkpoint_is_converted_once_when_trusted(toy_run, tmp_path, capsys):
    ckpt = torch.load(toy_run / "policy.pt", weights_only=True)
    ckpt["train_config"] = {"lr": np.float64(1e-3), "dims": np.array([1, 2])}  # numpy objects: not plain
    old = tmp_path / "old.pt"
    torch.save(ckpt, old)
    with pytest.raises(IncompatibleCheckpoint, match="convert-checkpoint --trust"):
        load_policy(old)
    new = tmp_path / "new.pt"
    _refused(capsys, ["convert-checkpoint", str(old), "--out", str(new)], "pass --trust")
    assert main(["convert-checkpoint", str(old), "--out", str(new), "--trust"]) == 0
    policy = load_policy(new)
    ref = load_policy(toy_run / "policy.pt")
    for a, b in zip(policy.state_dict().values(), ref.state_dict().values()):
        assert torch.equal(a, b)
    assert read(new, "diffusion_policy")["train_config"]["lr"] == 1e-3


def test_a_checkpoint_with_non_finite_weights_is_refused(toy_run, tmp_path):
    ckpt = torch.load(toy_run / "wm.pt", weights_only=True)
    key = next(k for k, v in ckpt["state_dict"].items() if v.is_floating_point())
    ckpt["state_dict"][key] = torch.full_like(ckpt["state_dict"][key], float("nan"))
    torch.save(ckpt, tmp_path / "nan.pt")
    with pytest.raises(IncompatibleCheckpoint, match="non-finite weights"):
        load_world_model(tmp_path / "nan.pt")
