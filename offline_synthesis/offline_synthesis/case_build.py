"""Build the project's New England cases from ANDES's ``ieee39_full`` case.

* ``case/ieee39_evshield.xlsx`` (:func:`build`): ``ieee39_full`` with MATPOWER loads.
* ``case/ieee39_static_exciters.xlsx`` (:func:`build_static_exciters`): the same
  network, loads and machines with high-gain static exciters (``SEXS``), governor
  time constants typical of TGOV1 data and re-tuned ``IEEEST`` stabilizers: a grid
  whose stabilizers matter (paper case studies 1 and 2).

Run ``python -m offline_synthesis.case_build [evshield|static_exciters] [OUT]`` to
regenerate a case file; ``case/README.md`` lists every change and why.
"""

from __future__ import annotations

import contextlib
import io
import sys
from pathlib import Path

from .case_spec import quiet_andes_logging

#: MATPOWER case39 loads (Pd MW, Qd Mvar) at the case's 19 load buses.
MATPOWER_LOADS = {
    3: (322.0, 2.4), 4: (500.0, 184.0), 7: (233.8, 84.0), 8: (522.0, 176.6),
    12: (8.53, 88.0), 15: (320.0, 153.0), 16: (329.0, 32.3), 18: (158.0, 30.0),
    20: (680.0, 103.0), 21: (274.0, 115.0), 23: (247.5, 84.6), 24: (308.6, -92.2),
    25: (224.0, 47.2), 26: (139.0, 17.0), 27: (281.0, 75.5), 28: (206.0, 27.6),
    29: (283.5, 26.9), 31: (9.2, 4.6), 39: (1104.0, 250.0),
}
#: IEEEST filter denominator 1 + A1 s + A2 s^2: a critically damped double pole at 100 rad/s.
PSS_A1_S = 0.02
PSS_A2_S2 = 1.0e-4


#: The static-exciter case: one ``SEXS`` per machine, replacing its ``IEEEX1``
#: (parameters on the machine base; see ``case/README.md`` for the source).
SEXS_PARAMS = dict(K=200.0, TATB=0.5, TB=2.0, TE=0.02, EMAX=7.0, EMIN=-6.4)
#: The static-exciter case's ``TGOV1N`` time constants, s (typical TGOV1 data).
GOVERNOR_PARAMS = dict(T1=0.5, T2=3.0, T3=10.0)
#: The static-exciter case's ``IEEEST`` data, every machine (speed input, washout
#: 10 s, two equal lead-lags per machine): the output of
#: ``python -m offline_synthesis.pss_tuning`` (phase compensation of the exciter-machine
#: loop, gain the smallest with every electromechanical mode damped >= 5 %).  The
#: filter ``A1``, ``A2`` and the output limits +-0.1 pu are the base case's.
_PSS_LEAD_S = (0.225, 0.22, 0.22, 0.22, 0.22, 0.18, 0.215, 0.2, 0.115, 0.28)
PSS_PARAMS = dict(MODE=1, A1=PSS_A1_S, A2=PSS_A2_S2, A3=0.0, A4=0.0, A5=0.0, A6=0.0,
                  T1=_PSS_LEAD_S, T2=0.05, T3=_PSS_LEAD_S, T4=0.05, T5=10.0, T6=10.0,
                  KS=3.0, LSMAX=0.1, LSMIN=-0.1)
#: Timestamp written into the xlsx core properties (reproducible bytes).
XLSX_TIMESTAMP = "2000-01-01T00:00:00Z"


def _quiet():
    return contextlib.redirect_stdout(io.StringIO())


def load_system(path) -> object:
    """The ANDES system of a case file, loaded quietly with ``setup=False`` (devices can be
    added or changed before ``setup()``)."""
    import andes

    quiet_andes_logging()
    with _quiet():
        return andes.load(str(path), setup=False, no_output=True, default_config=True)


def _remove_devices(model) -> None:
    """Delete every device of an ANDES model of a system loaded with ``setup=False``."""
    for param in model.params.values():
        del param.v[:]
    model.uid.clear()
    model.n = 0


def write_reproducible(ss, out_path) -> Path:
    """Write the loaded system ``ss`` to ``out_path`` (xlsx) with fixed timestamps.

    Equal data give equal bytes (and an equal
    :func:`~offline_synthesis.grid.case_digest`).  Written atomically.
    """
    import os

    from andes.io import xlsx

    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.xlsx")
    with _quiet():
        xlsx.write(ss, str(tmp), overwrite=True)
    make_reproducible(tmp)
    os.replace(tmp, out)
    return out


def make_reproducible(path: Path) -> None:
    """Rewrite an xlsx (a zip) with fixed timestamps in place."""
    import re
    import zipfile

    with zipfile.ZipFile(path) as zin:
        entries = [(info, zin.read(info.filename)) for info in zin.infolist()]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zout:
        for info, data in entries:
            if info.filename == "docProps/core.xml":
                data = re.sub(rb"(<dcterms:(?:created|modified)[^>]*>)[^<]*",
                              rb"\g<1>" + XLSX_TIMESTAMP.encode(), data)
            new = zipfile.ZipInfo(info.filename, date_time=(1980, 1, 1, 0, 0, 0))
            new.compress_type = zipfile.ZIP_DEFLATED
            new.external_attr = info.external_attr
            zout.writestr(new, data)
    path.write_bytes(buf.getvalue())


def static_exciter_system(base_case=None, *, sexs=None, governor=None, pss=None):
    """The base case (loaded, not set up) with the static-exciter case's changes.

    Parameters
    ----------
    base_case : path, optional
        Default: the project's ``ieee39_evshield.xlsx``.
    sexs, governor, pss : dict, optional
        Override :data:`SEXS_PARAMS`, :data:`GOVERNOR_PARAMS`, :data:`PSS_PARAMS`
        (a number: all devices alike; a tuple: one value per device in machine
        order); the PSS tuning script uses this.

    Notes
    -----
    Every ``IEEEX1`` is replaced by a ``SEXS`` on the same machine (idx
    ``SEXS_<k>``) and every ``IEEEST`` re-pointed to it; ``TGOV1N`` keeps its
    droop, limits and machine, with the time constants ``T1, T2, T3`` replaced.
    """
    from .grid import DEFAULT_CASE

    ss = load_system(base_case if base_case is not None else DEFAULT_CASE)
    sexs = {**SEXS_PARAMS, **(sexs or {})}
    governor = {**GOVERNOR_PARAMS, **(governor or {})}
    pss = {**PSS_PARAMS, **(pss or {})}
    if ss.IEEEX1.n != ss.GENROU.n or ss.IEEEST.n != ss.GENROU.n or ss.TGOV1N.n != ss.GENROU.n:
        raise RuntimeError("base case: expected one IEEEX1, TGOV1N and IEEEST per GENROU")
    old = dict(zip(ss.IEEEX1.idx.v, ss.IEEEX1.syn.v))
    _remove_devices(ss.IEEEX1)
    new_of = {}
    for k, (avr, syn) in enumerate(old.items(), 1):
        new_of[avr] = f"SEXS_{k}"
        ss.add("SEXS", dict(idx=f"SEXS_{k}", name=f"SEXS_{k}", syn=syn, **sexs))
    ss.IEEEST.avr.v[:] = [new_of[a] for a in ss.IEEEST.avr.v]
    for model, values in ((ss.IEEEST, pss), (ss.TGOV1N, governor)):
        for name, value in values.items():
            per_device = list(value) if isinstance(value, (tuple, list)) else [value] * model.n
            if len(per_device) != model.n:
                raise ValueError(f"{model.class_name}.{name}: {len(per_device)} values for "
                                 f"{model.n} devices")
            getattr(model, name).v[:] = per_device
    return ss


def build_static_exciters(out_path, base_case=None) -> Path:
    """Write ``ieee39_static_exciters.xlsx`` (:func:`static_exciter_system`) to ``out_path``."""
    return write_reproducible(static_exciter_system(base_case), out_path)


def build(out_path: Path) -> Path:
    """Write the modified case to ``out_path`` (xlsx) and return it."""
    import andes
    from andes.io import xlsx

    quiet_andes_logging()
    with contextlib.redirect_stdout(io.StringIO()):
        ss = andes.load(andes.get_case("ieee39/ieee39_full.xlsx"), setup=False,
                        no_output=True, default_config=True)
    buses = [int(b) for b in ss.PQ.bus.v]
    if sorted(buses) != sorted(MATPOWER_LOADS):
        raise RuntimeError(f"unexpected load buses in ieee39_full: {buses}")
    for i, bus in enumerate(buses):
        p_mw, q_mvar = MATPOWER_LOADS[bus]
        ss.PQ.p0.v[i] = p_mw / 100.0
        ss.PQ.q0.v[i] = q_mvar / 100.0
    ss.IEEEST.A1.v[:] = [PSS_A1_S] * ss.IEEEST.n
    ss.IEEEST.A2.v[:] = [PSS_A2_S2] * ss.IEEEST.n
    # the disabled Toggler event crashes step-by-step runs: remove it
    for name in ("Toggle", "Toggler"):
        model = getattr(ss, name, None)
        if model is not None and model.n:
            for param in model.params.values():
                del param.v[:]
            model.uid.clear()
            model.n = 0
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.redirect_stdout(io.StringIO()):
        xlsx.write(ss, str(out_path), overwrite=True)
    return out_path


#: Case name on the command line -> (builder, default output file name).
BUILDERS = {"evshield": (lambda out: build(Path(out)), "ieee39_evshield.xlsx"),
            "static_exciters": (build_static_exciters, "ieee39_static_exciters.xlsx")}


def main(argv=None) -> int:
    """``python -m offline_synthesis.case_build [evshield|static_exciters] [OUT]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    which = args.pop(0) if args and args[0] in BUILDERS else "evshield"
    builder, name = BUILDERS[which]
    target = Path(args[0]) if args else Path(__file__).parent / "case" / name
    print(builder(target))
    return 0


if __name__ == "__main__":
    sys.exit(main())
