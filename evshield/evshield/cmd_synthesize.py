"""``evshield synthesize``: design, verify and save an EV feedback gain file."""

from __future__ import annotations

from pathlib import Path

from .cmd_model import linearized, progress

CONTROLLERS = ("h2", "hinf", "mixed")


def add_parser(sub) -> None:
    p = sub.add_parser("synthesize", help="synthesize a verified H2 / Hinf / mixed EV feedback gain")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--controller", choices=CONTROLLERS)
    which.add_argument("--all-robust", action="store_true",
                       help="the three robust gains, as committed under "
                            "offline_synthesis/offline_synthesis/gains/ (give that folder as --out)")
    p.add_argument("--robust", action="store_true",
                   help="robust to EV-feedback uncertainty dB = H F E2 (equations 36, 38, 45-46)")
    p.add_argument("--order", type=int, default=30, help="reduced model order (Hankel truncation)")
    p.add_argument("--frame-period-s", type=float, default=0.01, help="PMU frame period, s")
    p.add_argument("--case", default=None, help="ANDES case file (default: the project's case)")
    p.add_argument("--out", required=True, metavar="PATH",
                   help="gain file stem (writes PATH.npz and PATH.json); with --all-robust: a folder")
    p.set_defaults(func=main)


def main(args) -> int:
    from offline_synthesis.gainfile import save_gain_file
    from offline_synthesis.pipeline import design_controller

    if args.order < 1:
        raise ValueError(f"--order must be positive, got {args.order}")
    jobs = ([(c, True, Path(args.out) / f"{c}_robust") for c in CONTROLLERS]
            if args.all_robust else [(args.controller, args.robust, Path(args.out))])
    progress("loading the ANDES case and linearizing")
    grid, model = linearized(args.case)
    for controller, robust, stem in jobs:
        label = f"{controller}{' robust' if robust else ''}"
        progress(f"{label}: synthesis of the order-{args.order} controller")
        gain = design_controller(model, controller, robust, order=args.order,
                                 frame_period_s=args.frame_period_s, case_hash=grid.case_hash,
                                 progress=lambda msg, label=label: progress(f"{label}: {msg}"))
        stem.parent.mkdir(parents=True, exist_ok=True)
        save_gain_file(stem, gain)
        progress(f"{label}: verified gain written to {stem}.npz / {stem}.json")
    return 0
