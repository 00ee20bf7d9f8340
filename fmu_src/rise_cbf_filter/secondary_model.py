"""The secondary model f_hat_k: a tanh multilayer perceptron evaluated with numpy only.

The paper (Sec. V) pairs the RISE disturbance observer with a pretrained DNN
``f_hat_k : R^2 -> R^2``, a tanh MLP 2-10-10-10-2 with 272 weights. This module is
the run-time side of that model: it loads the trained weights from an ``.npz``
archive (written by ``harness/training/secondary_model.py``) and evaluates the network
with numpy. It never imports torch, so the FMU needs numpy only.

Network, for ``L`` layers with weight matrices ``W_i`` of shape ``(out_i, in_i)``
and bias vectors ``b_i`` of shape ``(out_i,)``::

    h_0 = x
    h_i = tanh(W_i h_{i-1} + b_i),   i = 1, ..., L - 1
    y   = W_L h_{L-1} + b_L          (linear output layer)

File format (``.npz``, loadable with ``allow_pickle=False``):

- ``W1, b1, ..., WL, bL``: the layers, float arrays, ``W_i`` of shape ``(out, in)``
  (torch's ``nn.Linear.weight`` layout).
- ``meta_<name>``: optional metadata (training settings and report), each a plain
  number, boolean or string array (never an object array).
"""
from __future__ import annotations

import re
import zipfile
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

#: Where the shipped weights of the paper's secondary model live.
DEFAULT_WEIGHTS_PATH = Path(__file__).parent / "data" / "secondary_model.npz"

#: Layer sizes of the paper's network (input, three hidden layers, output).
PAPER_LAYER_SIZES = (2, 10, 10, 10, 2)

#: Prefix of the metadata keys in the ``.npz`` archive.
METADATA_PREFIX = "meta_"

_LAYER_KEY = re.compile(r"^([Wb])([1-9][0-9]*)$")


def _as_real_array(value, name: str) -> np.ndarray:
    """Convert one weight or bias to a finite float64 array, or raise ValueError.

    Parameters
    ----------
    value : array_like
        The weight matrix or bias vector.
    name : str
        Its name in messages (``"W1"``, ``"b3"``, ...).

    Returns
    -------
    ndarray
        A C-contiguous float64 copy.
    """
    array = np.asarray(value)
    if array.dtype == np.bool_ or not (np.issubdtype(array.dtype, np.integer)
                                       or np.issubdtype(array.dtype, np.floating)):
        raise ValueError(f"{name}: got dtype {array.dtype}, expected a real "
                         f"floating-point (or integer) array")
    array = np.array(array, dtype=np.float64, order="C", copy=True)
    n_bad = int(array.size - np.count_nonzero(np.isfinite(array)))
    if n_bad:
        raise ValueError(f"{name}: got {n_bad} non-finite value(s), expected all "
                         f"entries finite")
    return array


class MlpModel:
    """A tanh MLP with a linear output layer, evaluated with numpy.

    Parameters
    ----------
    weights : sequence of array_like
        Weight matrices ``W_1, ..., W_L``; ``W_i`` has shape ``(out_i, in_i)`` and
        ``in_{i+1} == out_i``.
    biases : sequence of array_like
        Bias vectors ``b_1, ..., b_L``; ``b_i`` has shape ``(out_i,)``.
    metadata : mapping of str to object, optional
        Free-form information (training settings, report); kept as a copy.

    Raises
    ------
    ValueError
        If the counts or shapes do not match ("got ..., expected ..."), a value is
        not finite, or a dtype is not real.

    Notes
    -----
    The arrays are copied and stored read-only. ``__call__`` reuses internal
    buffers, so one instance must not be evaluated from several threads at once;
    use :meth:`copy` to give each thread its own instance.

    Examples
    --------
    >>> model = MlpModel.load()                      # doctest: +SKIP
    >>> model(np.array([0.2, -0.5])).shape           # doctest: +SKIP
    (2,)
    """

    def __init__(self, weights: Sequence, biases: Sequence,
                 metadata: Mapping[str, object] | None = None) -> None:
        weights = list(weights)
        biases = list(biases)
        if not weights:
            raise ValueError("got 0 layers, expected at least one weight matrix")
        if len(weights) != len(biases):
            raise ValueError(f"got {len(weights)} weight matrices and {len(biases)} "
                             f"bias vectors, expected equal counts")
        checked_w = []
        checked_b = []
        n_in = None
        for i, (w, b) in enumerate(zip(weights, biases), start=1):
            w = _as_real_array(w, f"W{i}")
            b = _as_real_array(b, f"b{i}")
            if w.ndim != 2 or w.shape[0] == 0 or w.shape[1] == 0:
                raise ValueError(f"W{i}: got shape {w.shape}, expected a non-empty "
                                 f"2-D array of shape (out, in)")
            if n_in is not None and w.shape[1] != n_in:
                raise ValueError(f"W{i}: got shape {w.shape}, expected "
                                 f"({w.shape[0]}, {n_in}) to take the {n_in} "
                                 f"outputs of layer {i - 1}")
            if b.shape != (w.shape[0],):
                raise ValueError(f"b{i}: got shape {b.shape}, expected "
                                 f"({w.shape[0]},) to match W{i} of shape {w.shape}")
            w.flags.writeable = False
            b.flags.writeable = False
            checked_w.append(w)
            checked_b.append(b)
            n_in = w.shape[0]
        self._weights = tuple(checked_w)
        self._biases = tuple(checked_b)
        self._metadata = dict(metadata) if metadata is not None else {}
        self._layer_sizes = (checked_w[0].shape[1],) + tuple(w.shape[0] for w in checked_w)
        self._prepare_buffers()

    def _prepare_buffers(self) -> None:
        """Build the augmented matrices and the buffers used by ``__call__``.

        Each layer's bias is folded into its matrix, ``A_i = [W_i, b_i]`` of shape
        ``(out_i, in_i + 1)``, acting on a buffer ``[h_{i-1}; 1]``: one ``np.dot``
        and one in-place ``np.tanh`` per hidden layer, no allocation but the result.
        """
        self._in_shape = (self._layer_sizes[0],)
        augmented = [np.hstack([w, b[:, None]]) for w, b in zip(self._weights, self._biases)]
        # buffers[i] holds [h_i; 1] for i = 0 .. L-1 (h_0 = x).
        buffers = [np.ones(n + 1) for n in self._layer_sizes[:-1]]
        self._input_view = buffers[0][:-1]
        self._hidden_steps = tuple(
            (augmented[i], buffers[i], buffers[i + 1][:-1])
            for i in range(len(augmented) - 1)
        )
        self._output_matrix = augmented[-1]
        self._last_hidden = buffers[-1]
        self._output = np.empty(self._layer_sizes[-1])

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, path: str | Path = DEFAULT_WEIGHTS_PATH,
             layer_sizes: Sequence[int] | None = None) -> "MlpModel":
        """Load a model from an ``.npz`` archive with ``allow_pickle=False``.

        Parameters
        ----------
        path : str or Path, default DEFAULT_WEIGHTS_PATH
            The archive with keys ``W1, b1, ..., WL, bL`` and optional ``meta_*``.
        layer_sizes : sequence of int, optional
            If given, the loaded network must have exactly these layer sizes, e.g.
            ``PAPER_LAYER_SIZES``.

        Returns
        -------
        MlpModel
            The model; ``metadata`` holds the ``meta_*`` entries without the prefix.

        Raises
        ------
        FileNotFoundError
            If ``path`` does not exist.
        ValueError
            If the file is not an ``.npz`` archive, a key is missing or unexpected,
            an array is an object array (would need pickle) or has a bad shape or
            value, or the layer sizes differ from ``layer_sizes``. The message names
            the file and the key.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(
                f"secondary-model weights file {str(path)!r} not found; create it with "
                f"'python -m rise_cbf.harness.training.secondary_model --out {path}'")
        try:
            archive = np.load(path, allow_pickle=False)
        except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
            raise ValueError(f"{path}: not a readable .npz archive ({exc})") from exc
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise ValueError(f"{path}: got a single .npy array, expected an .npz "
                             f"archive with keys W1, b1, ...")
        with archive:
            arrays = {}
            for key in archive.files:
                try:
                    arrays[key] = archive[key]
                except ValueError as exc:  # object arrays need pickle
                    raise ValueError(
                        f"{path}: key {key!r} could not be loaded with "
                        f"allow_pickle=False ({exc}); expected a plain numeric or "
                        f"string array") from exc
                except (OSError, zipfile.BadZipFile, EOFError) as exc:
                    raise ValueError(f"{path}: key {key!r} is corrupt ({exc})") from exc
        weights, biases, metadata = cls._split_archive(arrays, path)
        try:
            model = cls(weights, biases, metadata)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc
        if layer_sizes is not None and model.layer_sizes != tuple(int(n) for n in layer_sizes):
            raise ValueError(f"{path}: got layer sizes {model.layer_sizes}, expected "
                             f"{tuple(int(n) for n in layer_sizes)}")
        return model

    @staticmethod
    def _split_archive(arrays: Mapping[str, np.ndarray], path: Path):
        """Sort the archive's arrays into weights, biases and metadata.

        Parameters
        ----------
        arrays : mapping of str to ndarray
            Every entry of the archive.
        path : Path
            The file, for messages.

        Returns
        -------
        weights, biases : list of ndarray
            In layer order.
        metadata : dict
            ``meta_<name>`` entries as ``name -> value``: 0-d arrays become Python
            scalars (int, float, bool, str), others nested lists.
        """
        layers: dict[str, dict[int, np.ndarray]] = {"W": {}, "b": {}}
        metadata: dict[str, object] = {}
        for key, value in arrays.items():
            match = _LAYER_KEY.match(key)
            if match:
                layers[match.group(1)][int(match.group(2))] = value
            elif key.startswith(METADATA_PREFIX) and len(key) > len(METADATA_PREFIX):
                if value.dtype.kind not in "biufUS":
                    raise ValueError(f"{path}: key {key!r} has dtype {value.dtype}, "
                                     f"expected a number, boolean or string array")
                metadata[key[len(METADATA_PREFIX):]] = (
                    value.item() if value.ndim == 0 else value.tolist())
            else:
                raise ValueError(f"{path}: unexpected key {key!r}, expected W<i>, b<i> "
                                 f"or {METADATA_PREFIX}<name>")
        n_layers = max(list(layers["W"]) + list(layers["b"]) + [0])
        if n_layers == 0:
            raise ValueError(f"{path}: missing key 'W1', expected weight arrays "
                             f"W1, b1, W2, b2, ...")
        expected = f"W1..W{n_layers} and b1..b{n_layers}"
        for i in range(1, n_layers + 1):
            for kind in ("W", "b"):
                if i not in layers[kind]:
                    raise ValueError(f"{path}: missing key '{kind}{i}', expected "
                                     f"keys {expected}")
        weights = [layers["W"][i] for i in range(1, n_layers + 1)]
        biases = [layers["b"][i] for i in range(1, n_layers + 1)]
        return weights, biases, metadata

    # --------------------------------------------------------------- properties
    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """Sizes ``(n_in, hidden..., n_out)``, e.g. ``(2, 10, 10, 10, 2)``."""
        return self._layer_sizes

    @property
    def n_inputs(self) -> int:
        """Input dimension ``n_in``."""
        return self._layer_sizes[0]


    @property
    def n_weights(self) -> int:
        """Number of trainable parameters (weights and biases); 272 for the paper."""
        return sum(w.size + b.size for w, b in zip(self._weights, self._biases))

    @property
    def weights(self) -> tuple[np.ndarray, ...]:
        """Read-only weight matrices ``W_i``, shapes ``(out_i, in_i)``."""
        return self._weights

    @property
    def biases(self) -> tuple[np.ndarray, ...]:
        """Read-only bias vectors ``b_i``, shapes ``(out_i,)``."""
        return self._biases

    @property
    def metadata(self) -> dict[str, object]:
        """A copy of the metadata (training settings and report when loaded)."""
        return dict(self._metadata)

    def arrays(self) -> dict[str, np.ndarray]:
        """The layers keyed as in the file format.

        Returns
        -------
        dict of str to ndarray
            ``{"W1": W_1, "b1": b_1, ...}``, ready for ``np.savez``.
        """
        out = {}
        for i, (w, b) in enumerate(zip(self._weights, self._biases), start=1):
            out[f"W{i}"] = w
            out[f"b{i}"] = b
        return out

    def copy(self) -> "MlpModel":
        """An independent instance with its own buffers (e.g. one per thread).

        Returns
        -------
        MlpModel
        """
        return MlpModel(self._weights, self._biases, self._metadata)

    def __repr__(self) -> str:
        return (f"MlpModel(layer_sizes={self._layer_sizes}, "
                f"n_weights={self.n_weights})")

    # --------------------------------------------------------------- evaluation
    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Evaluate the network at one state.

        Parameters
        ----------
        x : ndarray, shape (n_in,)
            The state, ``(2,)`` for the paper's network. Non-finite entries are not
            checked here (this runs at every control step) and propagate.

        Returns
        -------
        ndarray, shape (n_out,)
            ``f_hat(x)``, a fresh array the caller may keep or modify.

        Raises
        ------
        ValueError
            If ``x`` does not have shape ``(n_in,)``.
        """
        try:
            shape = x.shape
        except AttributeError:
            x = np.asarray(x, dtype=np.float64)
            shape = x.shape
        if shape != self._in_shape:
            raise ValueError(f"x: got shape {shape}, expected {self._in_shape}")
        self._input_view[...] = x
        dot, tanh = np.dot, np.tanh
        for matrix, source, target in self._hidden_steps:
            dot(matrix, source, out=target)
            tanh(target, out=target)
        dot(self._output_matrix, self._last_hidden, out=self._output)
        return self._output.copy()

    def evaluate_batch(self, x: np.ndarray) -> np.ndarray:
        """Evaluate the network at many states.

        Parameters
        ----------
        x : array_like, shape (N, n_in)
            The states, one per row.

        Returns
        -------
        ndarray, shape (N, n_out)
            ``f_hat`` of each row.

        Raises
        ------
        ValueError
            If ``x`` is not of shape ``(N, n_in)``.
        """
        h = np.asarray(x, dtype=np.float64)
        if h.ndim != 2 or h.shape[1] != self.n_inputs:
            raise ValueError(f"x: got shape {h.shape}, expected (N, {self.n_inputs})")
        last = len(self._weights) - 1
        for i, (w, b) in enumerate(zip(self._weights, self._biases)):
            h = h @ w.T + b
            if i < last:
                np.tanh(h, out=h)
        return h

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Analytic Jacobian ``d f_hat / d x`` at one state.

        ``J = W_L D_{L-1} W_{L-1} ... D_1 W_1`` with ``D_i = diag(1 - h_i^2)``.

        Parameters
        ----------
        x : array_like, shape (n_in,)
            The state.

        Returns
        -------
        ndarray, shape (n_out, n_in)
            ``J[j, k] = d f_hat_j / d x_k``.

        Raises
        ------
        ValueError
            If ``x`` does not have shape ``(n_in,)``.
        """
        h = np.asarray(x, dtype=np.float64)
        if h.shape != self._in_shape:
            raise ValueError(f"x: got shape {h.shape}, expected {self._in_shape}")
        jac = np.eye(self.n_inputs)
        for w, b in zip(self._weights[:-1], self._biases[:-1]):
            h = np.tanh(w @ h + b)
            jac = (1.0 - h * h)[:, None] * (w @ jac)
        return self._weights[-1] @ jac
