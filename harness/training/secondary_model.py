"""Pretrain the paper's secondary model f_hat_k (Sec. V) with torch.

The paper's DNN is a tanh MLP 2-10-10-10-2 (272 weights) "pretrained using noisy
data (Gaussian noise with nonzero mean) from a simulated trajectory of the system,
thereby leading to imperfect function approximation". The paper gives neither the
trajectory nor the noise; this module fixes them (see ``TrainingSettings`` and
``docs/secondary_model.md``):

- states: the unfiltered closed loop under the nominal spiral tracker,
  ``simulate_tracking(stop_time=20, step=1e-3, x0=(0, 0))`` (spiral radius 0 -> 2,
  covering the safe square [-1, 1]^2 and beyond), ``n_samples`` states evenly
  spaced in time;
- labels: ``y = f_k(x) + noise``, noise ~ N(mean=(2.5, 2.5), std=(0.5, 0.5)) per
  component. The nonzero mean biases the fit, so the DNN is imperfect on purpose
  (residual f_k - f_hat about -2.5 per component). The mean is calibrated so that
  the DNN alone (model-only filter, K = 5, 50 s, h = 1e-4) leaves the safe set by
  max B = 0.26, the paper's figure;
- training: full-batch Adam on the MSE, cosine learning-rate decay, float64,
  torch default initialisation, all seeded and deterministic on one CPU thread.

The result is written as an ``.npz`` for ``rise_cbf.rise_cbf_filter.secondary_model``, which
evaluates it with numpy only. torch is imported lazily inside the functions that
need it, so importing this module (or ``make_dataset`` / ``save_weights``) works
without torch.

Run ``rise-cbf train-model --out PATH`` (it calls :func:`main`; ``python -m
rise_cbf.harness.training.secondary_model --out PATH`` is the same). ``--out`` defaults to ``./secondary_model.npz``
in the current folder; the model shipped with the package (``DEFAULT_WEIGHTS_PATH``) is
written only with ``--out`` naming it and ``--overwrite-shipped``.
"""
from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from rise_cbf.plants.models.paper_example import TRACKER_GAIN, f_k_batch, f_k_jacobian, simulate_tracking
from rise_cbf.rise_cbf_filter.secondary_model import (
    DEFAULT_WEIGHTS_PATH,
    METADATA_PREFIX,
    MlpModel,
)

#: Version of the metadata layout written by :func:`save_weights`.
FORMAT_VERSION = 1


def _pair(value, name: str) -> tuple[float, float]:
    """Return ``value`` as a tuple of two finite floats (a scalar is repeated).

    Parameters
    ----------
    value : float or sequence of float
        One number, or one per state component.
    name : str
        Field name for messages.

    Returns
    -------
    tuple of float, length 2
    """
    array = np.atleast_1d(np.asarray(value, dtype=float))
    if array.shape == (1,):
        array = np.repeat(array, 2)
    if array.shape != (2,):
        raise ValueError(f"{name}: got shape {array.shape}, expected a number or 2 numbers")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: got {tuple(array)}, expected finite numbers")
    return float(array[0]), float(array[1])


def _require(condition: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``condition`` holds."""
    if not condition:
        raise ValueError(message)


def _is_int(value) -> bool:
    """True for Python / numpy integers, False for bools and everything else."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


@dataclass(frozen=True)
class TrainingSettings:
    """Everything that determines the trained weights.

    Parameters
    ----------
    seed : int, default 0
        Seeds both the label noise (``numpy.random.default_rng(seed)``) and torch's
        weight initialisation (``torch.manual_seed(seed)``). Must be >= 0.
    stop_time : float, default 20.0
        Length [s] of the simulated tracking trajectory (spiral radius 0.1 * t).
    step : float, default 1e-3
        Euler step [s] of that simulation.
    x0 : tuple of 2 float, default (0.0, 0.0)
        Initial state of the simulation.
    tracker_gain : float, default ``rise_cbf.plants.models.paper_example.TRACKER_GAIN``
        Gain K of the nominal tracker used to generate the trajectory.
    n_samples : int, default 4000
        Training states, taken evenly spaced in time from the trajectory.
    noise_mean : tuple of 2 float, default (2.5, 2.5)
        Mean of the Gaussian label noise, per component (the bias of the DNN).
        Calibrated: with 2.5 the DNN-alone case of Sec. V reaches max B = 0.26 over
        50 s (the paper's figure); max B grows about linearly with the mean
        (0.5 -> 0.058, 2.0 -> 0.211, 2.5 -> 0.260).
    noise_std : tuple of 2 float, default (0.5, 0.5)
        Standard deviation of the label noise, per component, >= 0.
    hidden_sizes : tuple of int, default (10, 10, 10)
        Hidden layer widths; input and output are 2.
    epochs : int, default 3000
        Full-batch Adam steps.
    learning_rate : float, default 1e-2
        Initial Adam learning rate.
    final_learning_rate : float, default 1e-4
        Learning rate reached at the last epoch (cosine decay), <= learning_rate.
    safe_half_width : float, default 1.0
        Half width c of the safe square [-c, c]^2 on which the report measures errors.
    grid_points : int, default 101
        Grid points per axis on that square.

    Raises
    ------
    ValueError
        If a count is not a positive integer, a length or rate is not positive,
        a standard deviation is negative, or the trajectory is shorter than
        ``n_samples``.
    """

    seed: int = 0
    stop_time: float = 20.0
    step: float = 1e-3
    x0: tuple[float, float] = (0.0, 0.0)
    tracker_gain: float = TRACKER_GAIN
    n_samples: int = 4000
    noise_mean: tuple[float, float] = (2.5, 2.5)
    noise_std: tuple[float, float] = (0.5, 0.5)
    hidden_sizes: tuple[int, ...] = (10, 10, 10)
    epochs: int = 3000
    learning_rate: float = 1e-2
    final_learning_rate: float = 1e-4
    safe_half_width: float = 1.0
    grid_points: int = 101

    def __post_init__(self) -> None:
        for name in ("seed", "n_samples", "epochs", "grid_points"):
            _require(_is_int(getattr(self, name)),
                     f"{name}: got {getattr(self, name)!r}, expected an integer")
        _require(self.seed >= 0, f"seed: got {self.seed}, expected >= 0")
        _require(self.n_samples >= 1, f"n_samples: got {self.n_samples}, expected >= 1")
        _require(self.epochs >= 1, f"epochs: got {self.epochs}, expected >= 1")
        _require(self.grid_points >= 2, f"grid_points: got {self.grid_points}, expected >= 2")
        for name in ("stop_time", "step", "tracker_gain", "learning_rate",
                     "final_learning_rate", "safe_half_width"):
            value = getattr(self, name)
            _require(isinstance(value, (int, float, np.floating, np.integer))
                     and not isinstance(value, bool) and math.isfinite(value) and value > 0,
                     f"{name}: got {value!r}, expected a finite number > 0")
            object.__setattr__(self, name, float(value))
        _require(self.final_learning_rate <= self.learning_rate,
                 f"final_learning_rate: got {self.final_learning_rate}, expected "
                 f"<= learning_rate = {self.learning_rate}")
        object.__setattr__(self, "x0", _pair(self.x0, "x0"))
        object.__setattr__(self, "noise_mean", _pair(self.noise_mean, "noise_mean"))
        std = _pair(self.noise_std, "noise_std")
        _require(min(std) >= 0.0, f"noise_std: got {std}, expected >= 0")
        object.__setattr__(self, "noise_std", std)
        hidden = tuple(self.hidden_sizes)
        _require(len(hidden) >= 1 and all(_is_int(n) and n >= 1 for n in hidden),
                 f"hidden_sizes: got {self.hidden_sizes!r}, expected positive integers")
        object.__setattr__(self, "hidden_sizes", tuple(int(n) for n in hidden))
        n_points = self.n_trajectory_points
        _require(self.n_samples <= n_points,
                 f"n_samples: got {self.n_samples}, expected <= {n_points} (the states "
                 f"of a {self.stop_time} s trajectory at step {self.step})")

    @property
    def n_trajectory_points(self) -> int:
        """Number of states ``simulate_tracking`` returns for these settings."""
        return int(round(self.stop_time / self.step)) + 1

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """``(2, *hidden_sizes, 2)``."""
        return (2,) + self.hidden_sizes + (2,)


def make_dataset(settings: TrainingSettings) -> tuple[np.ndarray, np.ndarray]:
    """Noisy samples of f_k along the simulated tracking trajectory.

    Parameters
    ----------
    settings : TrainingSettings

    Returns
    -------
    X : ndarray, shape (n_samples, 2)
        States, evenly spaced in time along ``simulate_tracking``.
    Y : ndarray, shape (n_samples, 2)
        ``f_k(X) + noise``, noise ~ N(noise_mean, noise_std^2) per component drawn
        from ``numpy.random.default_rng(settings.seed)``.
    """
    _, trajectory = simulate_tracking(settings.stop_time, settings.step, settings.x0,
                                      settings.tracker_gain)
    index = np.round(np.linspace(0, len(trajectory) - 1, settings.n_samples)).astype(int)
    states = np.ascontiguousarray(trajectory[index])
    rng = np.random.default_rng(settings.seed)
    noise = rng.normal(loc=settings.noise_mean, scale=settings.noise_std,
                       size=states.shape)
    return states, f_k_batch(states) + noise


def _import_torch():
    """Import torch, or raise ImportError saying that training needs it."""
    try:
        import torch  # optional dependency (the [train] extra), needed only to train
    except ImportError as exc:
        raise ImportError("training the secondary model needs torch (pip install "
                          "torch); the run-time model needs numpy only") from exc
    return torch


@contextlib.contextmanager
def _deterministic_torch(torch, seed: int):
    """Seed torch and make it deterministic on one thread; restore on exit.

    The global RNG state is forked (left untouched for the caller), and the
    thread count and the deterministic-algorithms flag are restored.
    """
    threads = torch.get_num_threads()
    deterministic = torch.are_deterministic_algorithms_enabled()
    try:
        with torch.random.fork_rng(devices=[]):
            torch.set_num_threads(1)
            torch.use_deterministic_algorithms(True)
            torch.manual_seed(seed)
            yield
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)


def build_network(layer_sizes: Sequence[int]):
    """The torch network ``Linear, Tanh, ..., Linear`` in float64, default init.

    Parameters
    ----------
    layer_sizes : sequence of int
        ``(n_in, hidden..., n_out)``.

    Returns
    -------
    torch.nn.Sequential
        Initialised from torch's global RNG (seed it first).
    """
    torch = _import_torch()
    sizes = [int(n) for n in layer_sizes]
    _require(len(sizes) >= 2 and min(sizes) >= 1,
             f"layer_sizes: got {tuple(layer_sizes)}, expected >= 2 positive sizes")
    layers = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(torch.nn.Linear(n_in, n_out, dtype=torch.float64))
        if i < len(sizes) - 2:
            layers.append(torch.nn.Tanh())
    return torch.nn.Sequential(*layers)


def model_from_network(network, metadata: dict | None = None) -> MlpModel:
    """Copy a network built by :func:`build_network` into a numpy ``MlpModel``.

    Parameters
    ----------
    network : torch.nn.Sequential
        ``Linear`` layers separated by ``Tanh``.
    metadata : dict, optional
        Passed to ``MlpModel``.

    Returns
    -------
    MlpModel
        Same weights, ``W_i`` in ``nn.Linear.weight`` layout ``(out, in)``.
    """
    torch = _import_torch()
    linear = [m for m in network if isinstance(m, torch.nn.Linear)]
    weights = [m.weight.detach().cpu().numpy().astype(np.float64) for m in linear]
    biases = [m.bias.detach().cpu().numpy().astype(np.float64) for m in linear]
    return MlpModel(weights, biases, metadata)


def _square_grid(settings: TrainingSettings) -> np.ndarray:
    """Grid of the safe square [-c, c]^2, shape (grid_points**2, 2)."""
    axis = np.linspace(-settings.safe_half_width, settings.safe_half_width,
                       settings.grid_points)
    g1, g2 = np.meshgrid(axis, axis, indexing="ij")
    return np.column_stack([g1.ravel(), g2.ravel()])


def evaluate_model(model: MlpModel, settings: TrainingSettings,
                   states: np.ndarray, labels: np.ndarray) -> dict:
    """Accuracy of a trained model against the noisy labels and the true f_k.

    Parameters
    ----------
    model : MlpModel
    settings : TrainingSettings
    states, labels : ndarray, shape (N, 2)
        The training data from :func:`make_dataset`.

    Returns
    -------
    dict
        ``final_loss`` (MSE vs the noisy labels, mean over N x 2 entries),
        ``label_noise_mse`` (MSE of the true f_k vs the labels, for scale),
        ``rms_error_train`` (sqrt of mean ||f_k - f_hat||^2 on the training states),
        ``rms_error_train_per_component``, ``max_error_square`` (max of
        ||f_k - f_hat||_2 on the grid of the safe square),
        ``max_abs_error_square_per_component``, ``mean_residual_square`` (mean of
        d = f_k - f_hat over that grid, per component) and
        ``max_residual_jacobian_norm_square`` (max spectral norm of dd/dx there).
    """
    fit = model.evaluate_batch(states)
    truth = f_k_batch(states)
    train_error = truth - fit
    grid = _square_grid(settings)
    residual = f_k_batch(grid) - model.evaluate_batch(grid)
    jac_norm = _max_residual_jacobian_norm(model, grid)
    return {
        "final_loss": float(np.mean((fit - labels) ** 2)),
        "label_noise_mse": float(np.mean((truth - labels) ** 2)),
        "rms_error_train": float(np.sqrt(np.mean(np.sum(train_error ** 2, axis=1)))),
        "rms_error_train_per_component": np.sqrt(np.mean(train_error ** 2, axis=0)).tolist(),
        "max_error_square": float(np.max(np.linalg.norm(residual, axis=1))),
        "max_abs_error_square_per_component": np.max(np.abs(residual), axis=0).tolist(),
        "mean_residual_square": np.mean(residual, axis=0).tolist(),
        "max_residual_jacobian_norm_square": jac_norm,
    }


def _max_residual_jacobian_norm(model: MlpModel, grid: np.ndarray) -> float:
    """max over the grid of the spectral norm of d(f_k - f_hat)/dx."""
    best = 0.0
    for x in grid:
        best = max(best, float(np.linalg.norm(f_k_jacobian(x) - model.jacobian(x), 2)))
    return best


def train(settings: TrainingSettings | None = None) -> tuple[MlpModel, dict]:
    """Train the secondary model; deterministic for given settings.

    Parameters
    ----------
    settings : TrainingSettings, optional
        Defaults to ``TrainingSettings()`` (the shipped model).

    Returns
    -------
    model : MlpModel
        The trained network (numpy), ``metadata`` = settings plus report.
    report : dict
        :func:`evaluate_model`'s numbers plus ``epochs``, ``n_samples``,
        ``n_weights``, ``initial_loss``, ``torch_version``, ``training_loop_s``
        (the Adam loop) and ``wall_time_s`` (data, training and evaluation).
    """
    settings = TrainingSettings() if settings is None else settings
    torch = _import_torch()
    started = time.perf_counter()
    states, labels = make_dataset(settings)
    with _deterministic_torch(torch, settings.seed):
        network = build_network(settings.layer_sizes)
        inputs = torch.from_numpy(states)
        targets = torch.from_numpy(labels)
        optimizer = torch.optim.Adam(network.parameters(), lr=settings.learning_rate)
        schedule = torch.optim.lr_scheduler.CosineAnnealingLR(
            optimizer, T_max=settings.epochs, eta_min=settings.final_learning_rate)
        initial_loss = None
        loop_started = time.perf_counter()
        for _ in range(settings.epochs):
            optimizer.zero_grad(set_to_none=True)
            loss = torch.mean((network(inputs) - targets) ** 2)
            if initial_loss is None:
                initial_loss = float(loss.item())
            loss.backward()
            optimizer.step()
            schedule.step()
        loop_time = time.perf_counter() - loop_started
        model = model_from_network(network)
    report = {
        "epochs": settings.epochs,
        "n_samples": settings.n_samples,
        "n_weights": model.n_weights,
        "initial_loss": initial_loss,
        **evaluate_model(model, settings, states, labels),
        "torch_version": str(torch.__version__),
    }
    report["training_loop_s"] = loop_time
    report["wall_time_s"] = time.perf_counter() - started
    metadata = _metadata(settings.layer_sizes, settings, report)
    return MlpModel(model.weights, model.biases, metadata), report


def _metadata(layer_sizes: Sequence[int], settings: TrainingSettings | None,
              report: dict | None) -> dict:
    """Settings and report as flat ``name -> value`` (timings left out: reproducible)."""
    metadata = {"format_version": FORMAT_VERSION, "activation": "tanh",
                "layer_sizes": [int(n) for n in layer_sizes],
                "generator": "rise_cbf.harness.training.secondary_model",
                "numpy_version": np.__version__}
    if settings is not None:
        for name, value in asdict(settings).items():
            metadata[f"setting_{name}"] = list(value) if isinstance(value, tuple) else value
    for name, value in (report or {}).items():
        if not name.endswith("_s"):
            metadata[f"report_{name}"] = value
    return metadata


def save_weights(model: MlpModel, path: str | Path,
                 settings: TrainingSettings | None = None,
                 report: dict | None = None) -> Path:
    """Write the model as an ``.npz`` loadable with ``allow_pickle=False``.

    Parameters
    ----------
    model : MlpModel
    path : str or Path
        Target file, written exactly there (no ``.npz`` appended) via a temporary
        file and an atomic rename; parent directories are created.
    settings : TrainingSettings, optional
        Stored as ``meta_setting_<field>``.
    report : dict, optional
        Stored as ``meta_report_<key>`` (numbers, strings, lists of numbers).

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ValueError
        If a metadata value cannot be stored as a plain (non-object) array.
    """
    path = Path(path)
    metadata = model.metadata
    if settings is not None or report is not None:
        metadata.update(_metadata(model.layer_sizes, settings, report))
    arrays = dict(model.arrays())
    for name, value in metadata.items():
        array = np.asarray(value)
        if array.dtype.kind not in "biufUS":
            raise ValueError(f"metadata {name!r}: got {value!r} (dtype {array.dtype}), "
                             f"expected a number, string or list of numbers")
        arrays[METADATA_PREFIX + name] = array
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez(handle, **arrays)
        os.chmod(tmp_name, 0o644)  # mkstemp creates 0600; ship a normal data file
        os.replace(tmp_name, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp_name)
        raise
    return path


def _format_report(report: dict) -> str:
    """One ``name: value`` line per report entry."""
    lines = []
    for name, value in report.items():
        if isinstance(value, float):
            value = f"{value:.6g}"
        elif isinstance(value, list):
            value = "(" + ", ".join(f"{v:.6g}" for v in value) + ")"
        lines.append(f"  {name}: {value}")
    return "\n".join(lines)


#: A negative number as a value, as ``rise_cbf.harness.cli.NEGATIVE_NUMBER`` (tests/test_cli_errors.py
#: checks they are the same; rise_cbf.harness.training sits below rise_cbf.harness.cli in the import graph).
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*(e[-+]?\d+)?|\.\d+(e[-+]?\d+)?|inf(inity)?|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """argparse that takes ``-5e-1`` as a value (``--noise-mean -5e-1``), not as an option."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER


#: ``--out`` of :func:`main` by default: a file in the current folder, never the shipped model.
DEFAULT_OUT = Path("secondary_model.npz")


def _is_shipped(path: Path) -> bool:
    """True when ``path`` is the shipped model file (``DEFAULT_WEIGHTS_PATH``), by any name."""
    shipped = Path(DEFAULT_WEIGHTS_PATH)
    with contextlib.suppress(OSError):
        if path.exists() and shipped.exists():
            return os.path.samefile(path, shipped)
    return path.resolve() == shipped.resolve()


def _out_problem(path: Path, overwrite_shipped: bool) -> str | None:
    """Why ``--out path`` cannot be written (checked before the training), or None."""
    if _is_shipped(path) and not overwrite_shipped:
        return (f"--out {path}: got the model shipped with the package ({DEFAULT_WEIGHTS_PATH}), expected another "
                "file; pass --overwrite-shipped to replace it")
    if path.is_dir():
        return f"--out {path}: got a folder, expected a .npz file"
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                return f"--out {path}: {parent} is a file, expected a folder"
            break
    return None


def main(argv: Sequence[str] | None = None, prog: str = "rise-cbf train-model") -> int:
    """Command line: train with the defaults (or overrides) and write the weights.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; ``sys.argv[1:]`` if None.
    prog : str, default "rise-cbf train-model"
        The program name of the usage line and the messages.

    Returns
    -------
    int
        Exit code: 0 on success, 1 if torch is missing or the file cannot be written.
        Bad arguments exit with 2 (argparse), an ``--out`` naming the shipped model
        without ``--overwrite-shipped`` too, before any training.
    """
    parser = make_parser(prog)
    args = parser.parse_args(argv)
    try:
        settings = TrainingSettings(seed=args.seed, epochs=args.epochs,
                                    n_samples=args.samples,
                                    noise_mean=tuple(args.noise_mean),
                                    noise_std=tuple(args.noise_std))
    except ValueError as exc:
        parser.error(str(exc))
    problem = _out_problem(args.out, args.overwrite_shipped)
    if problem is not None:
        parser.error(problem)
    try:
        model, report = train(settings)
    except ImportError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    try:
        path = save_weights(model, args.out, settings, report)
    except OSError as exc:
        print(f"{prog}: error: --out {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"trained {model!r} in {report['wall_time_s']:.1f} s, wrote {path}")
    print(_format_report(report))
    return 0


def make_parser(prog: str = "rise-cbf train-model") -> argparse.ArgumentParser:
    """The options of :func:`main` (``rise-cbf train-model``)."""
    defaults = TrainingSettings()
    parser = _Parser(
        prog=prog,
        description="Pretrain the paper's secondary model f_hat_k (tanh MLP "
                    "2-10-10-10-2) on noisy samples of f_k and write it as .npz.")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"output .npz (default: ./{DEFAULT_OUT} in the current folder). The model "
                             f"shipped with the package ({DEFAULT_WEIGHTS_PATH}) is refused unless "
                             "--overwrite-shipped is given")
    parser.add_argument("--overwrite-shipped", action="store_true",
                        help="allow --out to name the shipped model and replace it (default: refused, so that "
                             "a retraining never changes the installed package by accident)")
    parser.add_argument("--epochs", type=int, default=defaults.epochs,
                        help=f"full-batch Adam steps (default: {defaults.epochs})")
    parser.add_argument("--seed", type=int, default=defaults.seed,
                        help=f"seed of noise and initialisation (default: {defaults.seed})")
    parser.add_argument("--samples", type=int, default=defaults.n_samples,
                        help=f"training states (default: {defaults.n_samples})")
    parser.add_argument("--noise-mean", type=float, nargs="+", metavar="M",
                        default=list(defaults.noise_mean),
                        help="label-noise mean, one value or one per component "
                             f"(default: {defaults.noise_mean[0]} {defaults.noise_mean[1]})")
    parser.add_argument("--noise-std", type=float, nargs="+", metavar="S",
                        default=list(defaults.noise_std),
                        help="label-noise standard deviation, one value or one per "
                             f"component (default: {defaults.noise_std[0]} "
                             f"{defaults.noise_std[1]})")
    return parser


if __name__ == "__main__":
    sys.exit(main(prog="python -m rise_cbf.harness.training.secondary_model"))
