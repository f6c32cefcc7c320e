import os

# as in the command line: one BLAS thread (see eval/cli.py), set before numpy loads
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("DIFFSIM_GUIDE_JAX_CACHE", "")  # the mjx engine compiles afresh in tests: nothing written to ~/.cache

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def toy_run(tmp_path_factory):
    """The toy task's demonstrations, arrays, a tiny policy and a tiny world model, made once
    for the whole session (shared by the test processes) with the real command line."""
    from filelock import FileLock

    from eval.cli import main

    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "toy_run"  # the workers share one
    root.mkdir(exist_ok=True)
    with FileLock(str(root / "lock")):
        if not (root / "wm.pt").exists():
            assert main(["demos", "--task", "toy", "--num", "40", "--out", str(root / "toy.hdf5")]) == 0
            assert main(["arrays", "--task", "toy", "--data", str(root / "toy.hdf5"), "--out", str(root / "toy.npz")]) == 0
            assert main(["train-policy", "--task", "toy", "--data", str(root / "toy.npz"), "--out", str(root / "policy.pt"),
                         "--denoiser", "mlp", "--mlp-hidden", "128", "--mlp-layers", "2", "--steps", "1500",
                         "--batch-size", "128", "--lr", "1e-3"]) == 0
            assert main(["train-wm", "--task", "toy", "--data", str(root / "toy.npz"), "--out", str(root / "wm.tmp.pt"),
                         "--hidden", "64", "--layers", "2", "--steps", "300", "--batch-size", "64"]) == 0
            (root / "wm.tmp.pt").rename(root / "wm.pt")
    return root
