"""Build ``case/ieee39_evshield.xlsx`` from ANDES's ``ieee39_full`` case.

Run ``python -m offline_synthesis.case_build`` to regenerate the case file;
``case/README.md`` lists every change and why.
"""

from __future__ import annotations

import contextlib
import io
import logging
import sys
from pathlib import Path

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


def build(out_path: Path) -> Path:
    """Write the modified case to ``out_path`` (xlsx) and return it."""
    import andes
    from andes.io import xlsx

    andes.config_logger(stream_level=logging.ERROR)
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


if __name__ == "__main__":
    target = Path(__file__).parent / "case" / "ieee39_evshield.xlsx"
    print(build(Path(sys.argv[1]) if len(sys.argv) > 1 else target))
