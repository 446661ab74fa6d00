"""Versioned gain files: ``STEM.npz`` (arrays) + ``STEM.json`` (sidecar).

The sidecar records how the gain was made and checked and the SHA-256 of
the ``.npz`` bytes; :func:`load_gain_file` refuses a file whose bytes,
shapes or case do not match, with a one-line :class:`GainFileError`.

Arrays (``r`` reduced states, ``k = n_disturbance`` estimated disturbances, ``o = r + k``
observer states, ``n`` full states, ``m`` inputs, ``p`` outputs, ``q`` attacks):

====================  =========  ==============================================
``K``                 (m, o)     ``u = K x_hat``, MW (Mvar) per observer state
``L``                 (o, p)     continuous observer gain
``Ar Br Bdr Cr``                 reduced model (``z = T x``), r states
``T`` / ``Ti``        (r, n)     projection / lift, ``T @ Ti = I``
``Ad_obs Bd_obs Ld_obs``         observer on frames (``observer.DiscreteObserver``), o states
``C_obs``             (p, o)     observer output matrix, ``[Cr, 0]``
``frame_period_s``    ()         PMU frame period, seconds
====================  =========  ==============================================

With a disturbance observer (``n_disturbance = k > 0``, see
:func:`observer.augment_disturbance`) the observer state is ``x_hat = [z_hat; d_hat]``: the
reduced state and ``k`` constant load disturbances (MW) entering along ``E``, stored in the
sidecar as ``extra["observer"]["E"]`` ((r, k)).  Files written before ``C_obs`` and
``n_disturbance`` existed load with ``n_disturbance = 0`` and ``C_obs = Cr``.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from . import __version__
from .errors import GainFileError

FORMAT_VERSION = 1
ARRAYS = ("K", "L", "Ar", "Br", "Bdr", "Cr", "T", "Ti", "Ad_obs", "Bd_obs", "Ld_obs",
          "frame_period_s")
#: Arrays written by this version that older files lack (filled in on load, see GainFile).
OPTIONAL_ARRAYS = ("C_obs",)


@dataclasses.dataclass(frozen=True)
class GainFile:
    """Contents of one gain file (see the module table for the arrays).

    Metadata attributes are those of the JSON sidecar: ``controller``,
    ``robust``, ``order``, ``eps``, ``lam``, ``M``, ``r_weight``,
    ``case_hash``, ``model_digest`` (``LinearModel.digest()`` of the full
    model), ``solver``, ``status``, ``gamma2``, ``rho``, ``alpha`` (LMI
    bounds), ``verification`` (``VerificationResult.to_dict()``),
    ``margins`` (``DiskMarginTable.to_dict()`` or None), ``created_utc``,
    ``software_version``, ``input_names``, ``output_names``,
    ``disturbance_names``, ``extra`` (free-form dict, e.g. timings),
    ``n_disturbance`` (disturbance states of the observer, 0 for a plain observer).
    ``C_obs`` defaults to ``[Cr, 0]`` (``n_disturbance`` zero columns).
    """

    K: np.ndarray
    L: np.ndarray
    Ar: np.ndarray
    Br: np.ndarray
    Bdr: np.ndarray
    Cr: np.ndarray
    T: np.ndarray
    Ti: np.ndarray
    Ad_obs: np.ndarray
    Bd_obs: np.ndarray
    Ld_obs: np.ndarray
    frame_period_s: float
    controller: str
    robust: bool
    order: int
    eps: float
    lam: float | None
    M: float
    r_weight: float
    case_hash: str
    model_digest: str
    solver: str
    status: str
    gamma2: float | None
    rho: float | None
    alpha: float | None
    verification: dict
    margins: dict | None
    input_names: tuple
    output_names: tuple
    disturbance_names: tuple
    created_utc: str = ""
    software_version: str = __version__
    extra: dict = dataclasses.field(default_factory=dict)
    n_disturbance: int = 0
    C_obs: np.ndarray | None = None

    def __post_init__(self):
        if self.C_obs is None:
            Cr = np.asarray(self.Cr, dtype=float)
            object.__setattr__(self, "C_obs", np.hstack(
                [Cr, np.zeros((Cr.shape[0], int(self.n_disturbance)))]))

    @property
    def n_observer_states(self) -> int:
        """``order + n_disturbance``: states of ``x_hat``, columns of ``K``."""
        return int(self.order) + int(self.n_disturbance)

    def observer_model(self):
        """The model the observer runs on, as a :class:`linear.LinearModel`.

        The reduced model itself (:meth:`reduced_model`) for a plain observer; with a
        disturbance observer ``(A_o, B_o, C_o)`` of :func:`observer.augment_disturbance`
        (``E`` from ``extra["observer"]["E"]``), the attack input padded with zeros and the
        state names ``z0 ... d0 ...``.  Use it with ``K`` and ``L`` (e.g.
        :func:`verify.discrete_loop_matrix`).

        Raises
        ------
        GainFileError
            If ``n_disturbance > 0`` and the sidecar has no ``E`` of shape (r, k).
        """
        red = self.reduced_model()
        k = int(self.n_disturbance)
        if k == 0:
            return red
        from .observer import disturbance_model
        obs = self.extra.get("observer") if isinstance(self.extra, dict) else None
        E = np.asarray(obs.get("E") if isinstance(obs, dict) else None, dtype=float)
        if E.shape != (red.n_states, k):
            raise GainFileError(f"gain file: n_disturbance {k} but extra['observer']['E'] has "
                                f"shape {E.shape}, expected {(red.n_states, k)}")
        return disturbance_model(red, E)

    def reduced_model(self):
        """The reduced design model ``(Ar, Br, Bdr, Cr)`` as a :class:`linear.LinearModel`
        (state names ``z0 ...``, channel names from the sidecar)."""
        from .linear import LinearModel
        p, m, q = self.Cr.shape[0], self.Br.shape[1], self.Bdr.shape[1]
        return LinearModel(A=self.Ar, B=self.Br, Bd=self.Bdr, C=self.Cr, D=np.zeros((p, m)),
                           Dd=np.zeros((p, q)),
                           state_names=tuple(f"z{i}" for i in range(self.Ar.shape[0])),
                           input_names=tuple(self.input_names),
                           disturbance_names=tuple(self.disturbance_names),
                           output_names=tuple(self.output_names))

    def shapes(self) -> dict:
        """Expected shape of each array from ``order``, channel counts and ``T``."""
        r, n = self.order, self.T.shape[1] if np.ndim(self.T) == 2 else -1
        o = self.n_observer_states
        m, p, q = len(self.input_names), len(self.output_names), len(self.disturbance_names)
        return {"K": (m, o), "L": (o, p), "Ar": (r, r), "Br": (r, m), "Bdr": (r, q),
                "Cr": (p, r), "T": (r, n), "Ti": (n, r), "Ad_obs": (o, o), "Bd_obs": (o, m),
                "Ld_obs": (o, p), "C_obs": (p, o), "frame_period_s": ()}


def _paths(path_or_stem) -> tuple[Path, Path]:
    p = Path(path_or_stem)
    if p.suffix in (".npz", ".json"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".npz"), p.with_name(p.name + ".json")


def _check_shapes(gf: GainFile, where: str) -> None:
    for name, shape in gf.shapes().items():
        found = np.shape(getattr(gf, name))
        if found != shape:
            raise GainFileError(f"{where}: array {name} has shape {found}, expected {shape}")
        if not np.all(np.isfinite(getattr(gf, name))):
            raise GainFileError(f"{where}: array {name} is not finite")


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def save_gain_file(stem, gain: GainFile) -> tuple[Path, Path]:
    """Write ``STEM.npz`` and ``STEM.json``; return both paths.

    Each file is written to a temporary name and renamed, npz first, so a
    reader never sees a sidecar without its arrays.
    """
    npz_path, json_path = _paths(stem)
    _check_shapes(gain, f"save_gain_file({npz_path.name})")
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(getattr(gain, k), dtype=float)
                     for k in ARRAYS + OPTIONAL_ARRAYS})
    data = buf.getvalue()
    meta = {f.name: getattr(gain, f.name) for f in dataclasses.fields(gain)
            if f.name not in ARRAYS + OPTIONAL_ARRAYS}
    meta["frame_period_s"] = float(gain.frame_period_s)
    meta["created_utc"] = gain.created_utc or datetime.datetime.now(
        datetime.timezone.utc).isoformat(timespec="seconds")
    meta["format_version"] = FORMAT_VERSION
    meta["npz_sha256"] = hashlib.sha256(data).hexdigest()
    meta["npz_file"] = npz_path.name
    text = json.dumps(meta, indent=2, sort_keys=True, default=_json_default, allow_nan=False)
    npz_path.parent.mkdir(parents=True, exist_ok=True)
    for path, payload in ((npz_path, data), (json_path, text.encode())):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(payload)
        os.replace(tmp, path)
    return npz_path, json_path


def load_gain_file(path_or_stem, expected_case_hash: str | None = None) -> GainFile:
    """Read a gain file written by :func:`save_gain_file`.

    Parameters
    ----------
    path_or_stem : str or Path
        ``STEM``, ``STEM.npz`` or ``STEM.json``.
    expected_case_hash : str, optional
        If given, the sidecar's ``case_hash`` must equal it.

    Raises
    ------
    GainFileError
        Missing file, unreadable JSON or npz, format version, SHA-256
        mismatch, wrong or missing arrays, or case-hash mismatch.
    """
    npz_path, json_path = _paths(path_or_stem)
    name = npz_path.with_suffix("").name
    try:
        meta = json.loads(json_path.read_text())
    except FileNotFoundError:
        raise GainFileError(f"gain file {name}: sidecar {json_path} not found") from None
    except (OSError, ValueError) as exc:
        raise GainFileError(f"gain file {name}: sidecar {json_path.name} unreadable: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format_version") != FORMAT_VERSION:
        found = meta.get("format_version") if isinstance(meta, dict) else None
        raise GainFileError(f"gain file {name}: format_version {found!r}, expected {FORMAT_VERSION}")
    try:
        data = npz_path.read_bytes()
    except FileNotFoundError:
        raise GainFileError(f"gain file {name}: arrays {npz_path} not found") from None
    sha = hashlib.sha256(data).hexdigest()
    if sha != meta.get("npz_sha256"):
        raise GainFileError(f"gain file {name}: {npz_path.name} is corrupted or was replaced "
                            f"(sha256 {sha[:12]}..., sidecar says "
                            f"{str(meta.get('npz_sha256'))[:12]}...)")
    if expected_case_hash is not None and meta.get("case_hash") != expected_case_hash:
        raise GainFileError(f"gain file {name}: made for case {meta.get('case_hash')!r}, "
                            f"not the case in use {expected_case_hash!r}")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            missing = [k for k in ARRAYS if k not in z.files]
            if missing:
                raise GainFileError(f"gain file {name}: arrays missing: {', '.join(missing)}")
            arrays = {k: np.array(z[k]) for k in ARRAYS + OPTIONAL_ARRAYS if k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise GainFileError(f"gain file {name}: {npz_path.name} unreadable: {exc}") from None
    arrays["frame_period_s"] = float(arrays["frame_period_s"]) if np.shape(
        arrays["frame_period_s"]) == () else arrays["frame_period_s"]
    fields = {f.name for f in dataclasses.fields(GainFile)}
    kwargs = {k: v for k, v in meta.items()
              if k in fields and k not in ARRAYS + OPTIONAL_ARRAYS}
    for k in ("input_names", "output_names", "disturbance_names"):
        kwargs[k] = tuple(kwargs.get(k, ()))
    try:
        kwargs["n_disturbance"] = int(kwargs.get("n_disturbance", 0))
        gf = GainFile(**arrays, **kwargs)
    except (TypeError, ValueError) as exc:
        raise GainFileError(f"gain file {name}: sidecar incomplete: {exc}") from None
    _check_shapes(gf, f"gain file {name}")
    return gf
