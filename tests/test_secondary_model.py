"""Tests of the secondary model f_hat_k: numpy run time, file format, training.

Needs ``/work/main`` and ``/work/main/fmu_src`` on the import path. torch is only
needed by the tests that train or compare against torch (skipped without it).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rise_cbf.harness.training.secondary_model import (
    TrainingSettings,
    build_network,
    main,
    make_dataset,
    model_from_network,
    save_weights,
    train,
)
from rise_cbf.plants.models.paper_example import f_k_batch
from rise_cbf.rise_cbf_filter.secondary_model import (
    DEFAULT_WEIGHTS_PATH,
    PAPER_LAYER_SIZES,
    MlpModel,
)

#: Assumption 3 of the paper with Sec. V's d_bar: ||f_k - f_hat|| <= 3 on the square.
D_BAR = 3.0

#: Small settings for fast training tests (about 0.1 s per training).
TINY = dict(stop_time=2.0, n_samples=100, epochs=20, grid_points=5)


def _random_model(seed: int = 1, sizes=PAPER_LAYER_SIZES) -> MlpModel:
    rng = np.random.default_rng(seed)
    weights = [rng.normal(size=(n_out, n_in)) for n_in, n_out in zip(sizes[:-1], sizes[1:])]
    biases = [rng.normal(size=n_out) for n_out in sizes[1:]]
    return MlpModel(weights, biases)


def _square_grid(n: int = 41) -> np.ndarray:
    axis = np.linspace(-1.0, 1.0, n)
    g1, g2 = np.meshgrid(axis, axis, indexing="ij")
    return np.column_stack([g1.ravel(), g2.ravel()])


@pytest.fixture(scope="module")
def shipped() -> MlpModel:
    return MlpModel.load(DEFAULT_WEIGHTS_PATH, layer_sizes=PAPER_LAYER_SIZES)


# ----------------------------------------------------------------- numpy vs torch
def _independent_torch_forward(torch, model: MlpModel, x: np.ndarray) -> np.ndarray:
    """Forward pass written directly with torch.nn.functional, not via the harness."""
    h = torch.from_numpy(x)
    n = len(model.weights)
    for i, (w, b) in enumerate(zip(model.weights, model.biases)):
        h = torch.nn.functional.linear(h, torch.from_numpy(w.copy()), torch.from_numpy(b.copy()))
        if i < n - 1:
            h = torch.tanh(h)
    return h.numpy()


def test_numpy_forward_equals_torch_network():
    torch = pytest.importorskip("torch")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(3)
        network = build_network(PAPER_LAYER_SIZES)
    model = model_from_network(network)
    assert model.n_weights == 272
    x = np.random.default_rng(0).uniform(-3.0, 3.0, size=(300, 2))
    with torch.no_grad():
        expected = network(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(model.evaluate_batch(x), expected, rtol=0, atol=1e-12)
    single = np.array([model(row) for row in x])
    np.testing.assert_allclose(single, expected, rtol=0, atol=1e-12)


def test_shipped_forward_equals_torch(shipped):
    torch = pytest.importorskip("torch")
    x = np.random.default_rng(1).uniform(-2.5, 2.5, size=(300, 2))
    expected = _independent_torch_forward(torch, shipped, x)
    np.testing.assert_allclose(shipped.evaluate_batch(x), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array([shipped(row) for row in x]), expected,
                               rtol=0, atol=1e-12)


def test_runtime_module_does_not_import_torch():
    code = ("import sys, rise_cbf.rise_cbf_filter.secondary_model as m; m.MlpModel.load(); "
            "import rise_cbf.harness.training.secondary_model; "
            "sys.exit(1 if 'torch' in sys.modules else 0)")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr or "torch was imported"


# ------------------------------------------------------------------ shipped file
def test_shipped_weights_load_without_pickle(shipped):
    with np.load(DEFAULT_WEIGHTS_PATH, allow_pickle=False) as archive:
        for key in archive.files:
            assert archive[key].dtype != object
        assert {f"{k}{i}" for k in "Wb" for i in range(1, 5)} <= set(archive.files)
    assert shipped.n_weights == 272
    assert shipped.layer_sizes == (2, 10, 10, 10, 2)
    meta = shipped.metadata
    assert meta["activation"] == "tanh"
    assert meta["setting_seed"] == 0
    assert meta["setting_noise_mean"] == [2.5, 2.5]
    assert meta["setting_noise_std"] == [0.5, 0.5]
    assert meta["report_n_weights"] == 272


def test_shipped_model_is_imperfect_and_biased(shipped):
    """Negative control: the DNN alone is off by about -noise_mean on the square."""
    grid = _square_grid()
    residual = f_k_batch(grid) - shipped.evaluate_batch(grid)
    error = np.linalg.norm(residual, axis=1)
    assert error.max() > 0.1, "the shipped DNN is unexpectedly accurate"
    mean = residual.mean(axis=0)
    assert np.all(mean < -0.2), f"mean residual {mean} is not clearly negative"
    # ... but each component stays within the paper's d_bar: for the box barriers
    # grad B_i = +-e_j, so chi_i's d_bar ||grad B_i|| bounds |grad B_i^T d| = |d_j|.
    # (||d||_2 itself reaches about 3.6 > d_bar: the calibrated bias of 2.5 per
    # component, see docs/secondary_model.md.)
    assert np.abs(residual).max() < D_BAR


# ------------------------------------------------------------------- validation
@pytest.mark.parametrize("weights, biases", [
    ([np.ones((10, 2))], [np.ones(3)]),                                  # bias size
    ([np.ones(20)], [np.ones(10)]),                                      # W 1-D
    ([np.ones((10, 2)), np.ones((2, 5))], [np.ones(10), np.ones(2)]),    # chain
    ([np.ones((10, 2))], [np.ones(10), np.ones(2)]),                     # counts
    ([], []),                                                            # empty
    ([np.full((2, 2), np.nan)], [np.zeros(2)]),                          # non-finite
    ([np.ones((2, 2), dtype=complex)], [np.zeros(2)]),                   # dtype
])
def test_construction_validates_shapes(weights, biases):
    with pytest.raises(ValueError, match="got .*expected"):
        MlpModel(weights, biases)


@pytest.mark.parametrize("method", ["__call__", "jacobian"])
@pytest.mark.parametrize("x", [np.zeros(3), np.zeros((2, 1)), np.zeros(()), [1.0]])
def test_single_state_shape_is_checked(method, x):
    model = _random_model()
    with pytest.raises(ValueError, match=r"got shape .* expected \(2,\)"):
        getattr(model, method)(x)


def test_batch_shape_is_checked():
    with pytest.raises(ValueError, match="got shape .* expected"):
        _random_model().evaluate_batch(np.zeros((4, 3)))


def test_call_returns_fresh_array_and_accepts_lists():
    model = _random_model()
    first = model(np.array([0.1, 0.2]))
    first[:] = 1e9
    np.testing.assert_array_equal(model([0.1, 0.2]), model(np.array([0.1, 0.2])))
    assert not np.any(model([0.1, 0.2]) == 1e9)
    assert model.weights[0].flags.writeable is False


def test_jacobian_matches_central_differences():
    model = _random_model(seed=4)
    h = 1e-6
    for x in np.random.default_rng(2).uniform(-2.0, 2.0, size=(20, 2)):
        numeric = np.column_stack([
            (model(x + h * e) - model(x - h * e)) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(model.jacobian(x), numeric, rtol=1e-6, atol=1e-7)


# ---------------------------------------------------------------------- loading
def _save_like_shipped(path: Path, drop=(), **extra) -> Path:
    arrays = _random_model().arrays()
    arrays = {k: v for k, v in arrays.items() if k not in drop}
    arrays.update(extra)
    np.savez(path, **arrays)
    return path


def test_load_missing_file(tmp_path):
    path = tmp_path / "nope.npz"
    with pytest.raises(FileNotFoundError, match="nope.npz"):
        MlpModel.load(path)


def test_load_rejects_object_array(tmp_path):
    path = _save_like_shipped(tmp_path / "obj.npz",
                              meta_note=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match=r"obj\.npz.*meta_note.*allow_pickle=False"):
        MlpModel.load(path)


def test_load_rejects_object_weights(tmp_path):
    path = _save_like_shipped(tmp_path / "objw.npz", drop=("W2",),
                              W2=np.empty((10, 10), dtype=object))
    with pytest.raises(ValueError, match=r"objw\.npz.*'W2'"):
        MlpModel.load(path)


def test_load_missing_key(tmp_path):
    path = _save_like_shipped(tmp_path / "missing.npz", drop=("b3",))
    with pytest.raises(ValueError, match=r"missing\.npz.*missing key 'b3'"):
        MlpModel.load(path)


def test_load_unexpected_key_and_bad_shape(tmp_path):
    path = _save_like_shipped(tmp_path / "extra.npz", junk=np.zeros(3))
    with pytest.raises(ValueError, match=r"extra\.npz.*unexpected key 'junk'"):
        MlpModel.load(path)
    path = _save_like_shipped(tmp_path / "shape.npz", drop=("b2",), b2=np.zeros(7))
    with pytest.raises(ValueError, match=r"shape\.npz: b2: got shape \(7,\), expected \(10,\)"):
        MlpModel.load(path)


def test_load_not_an_archive_and_wrong_sizes(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="bad.npz"):
        MlpModel.load(bad)
    small = tmp_path / "small.npz"
    np.savez(small, **MlpModel([np.ones((3, 2))], [np.zeros(3)]).arrays())
    with pytest.raises(ValueError, match=r"got layer sizes \(2, 3\), expected"):
        MlpModel.load(small, layer_sizes=PAPER_LAYER_SIZES)


# --------------------------------------------------------------------- training
def test_settings_validation():
    for bad in (dict(noise_std=(-0.1, 0.5)), dict(epochs=0), dict(n_samples=0),
                dict(step=0.0), dict(seed=-1), dict(n_samples=10 ** 9),
                dict(learning_rate=1e-5), dict(hidden_sizes=(10, 0)), dict(epochs=1.5)):
        with pytest.raises(ValueError, match="got .*expected"):
            TrainingSettings(**bad)
    assert TrainingSettings(noise_mean=0.3).noise_mean == (0.3, 0.3)


def test_dataset_noise_has_the_configured_mean():
    settings = TrainingSettings(stop_time=5.0, n_samples=2000)
    x, y = make_dataset(settings)
    assert x.shape == y.shape == (2000, 2)
    noise = y - f_k_batch(x)
    np.testing.assert_allclose(noise.mean(axis=0), [2.5, 2.5], atol=0.05)
    np.testing.assert_allclose(noise.std(axis=0), [0.5, 0.5], atol=0.05)


def test_short_training_is_deterministic_and_round_trips(tmp_path):
    pytest.importorskip("torch")
    settings = TrainingSettings(**TINY)
    model_a, report_a = train(settings)
    model_b, _ = train(settings)
    for wa, wb in zip(model_a.weights + model_a.biases, model_b.weights + model_b.biases):
        assert wa.tobytes() == wb.tobytes()
    assert model_a.n_weights == 272
    assert report_a["final_loss"] < report_a["initial_loss"]
    path = save_weights(model_a, tmp_path / "tiny.weights", settings, report_a)
    assert path == tmp_path / "tiny.weights"       # no ".npz" appended
    loaded = MlpModel.load(path)
    for wa, wl in zip(model_a.weights + model_a.biases, loaded.weights + loaded.biases):
        assert wa.tobytes() == wl.tobytes()
    assert loaded.metadata["setting_epochs"] == TINY["epochs"]
    assert loaded.metadata["report_final_loss"] == report_a["final_loss"]


def test_other_seed_gives_other_weights():
    pytest.importorskip("torch")
    a, _ = train(TrainingSettings(**TINY))
    b, _ = train(TrainingSettings(**TINY, seed=1))
    assert not np.array_equal(a.weights[0], b.weights[0])


def test_training_leaves_torch_global_state_alone():
    torch = pytest.importorskip("torch")
    threads = torch.get_num_threads()
    deterministic = torch.are_deterministic_algorithms_enabled()
    rng_state = torch.get_rng_state()
    train(TrainingSettings(**TINY))
    assert torch.get_num_threads() == threads
    assert torch.are_deterministic_algorithms_enabled() == deterministic
    assert torch.equal(torch.get_rng_state(), rng_state)


def test_main_writes_weights(tmp_path, capsys):
    pytest.importorskip("torch")
    out = tmp_path / "cli.npz"
    assert main(["--out", str(out), "--epochs", "3", "--samples", "50",
                 "--seed", "2", "--noise-mean", "0.1", "--noise-std", "0.2", "0.3"]) == 0
    model = MlpModel.load(out, layer_sizes=PAPER_LAYER_SIZES)
    assert model.metadata["setting_noise_mean"] == [0.1, 0.1]
    assert model.metadata["setting_noise_std"] == [0.2, 0.3]
    assert "mean_residual_square" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--out", str(out), "--epochs", "0"])
