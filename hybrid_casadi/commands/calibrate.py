"""``hybrid-casadi calibrate``: least squares of model parameters to a batch's measured positions
(`hybrid_casadi.calibration`, docs/sensitivity.md)."""

from __future__ import annotations

from . import EXIT_FAILED, EXIT_OK, add_parser

EXAMPLES = [
    "hybrid-casadi calibrate problems/experiments_24.toml --measured data/measured_synthetic.csv "
    "--fit tube.youngs_modulus --out out/cal",
    "hybrid-casadi calibrate problems/experiments_24.toml --measured data/measured_synthetic.csv "
    "--fit tube.youngs_modulus,tube.tendons.0.angle,magnet.position[2] --model coupled --out out/cal",
]


def register(sub) -> None:
    c = add_parser(sub, "calibrate", "fit model parameters to measured ball positions", EXAMPLES)
    c.add_argument("problem", metavar="BATCH", help="batch file (TOML): the experiments")
    c.add_argument("--measured", required=True, metavar="CSV",
                   help="case, tube_tip_proxy_x/y/z, tip_x/y/z (m), as batch --measured; optionally also "
                        "centreline_s, centreline_x/y/z (m): then a row is either a case's tip row (the "
                        "centreline cells empty) or a point at arc length centreline_s from the base on "
                        "the centreline of the case's tube-only run (the chain removed; the tip cells "
                        "empty), and tip rows become optional")
    c.add_argument("--fit", required=True, metavar="NAMES",
                   help="comma-separated parameter names (SI units), e.g. tube.youngs_modulus,tube.tendons.0.angle")
    c.add_argument("--model", choices=("sequential", "coupled"), default="sequential",
                   help="the mechanics model fitted")
    c.add_argument("--out", default="out", metavar="DIR",
                   help="writes calibration.json, calibrated.toml, table.md there")
    c.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE",
                   help="override a key of every case (SI units); repeatable")


def run(args) -> int:
    from .. import api

    res = api.calibrate(args.problem, args.measured, args.fit, model=args.model, out=args.out,
                        overrides=tuple(args.overrides))
    width = max(len(n) for n in res["fit"])
    points = f", {res['centreline_points']} centreline points" if res.get("centreline_points") else ""
    print(f"calibration ({res['model']} model, {res['measured_coordinates']} measured coordinates{points}): "
          f"{res['status']} after {res['iterations']} evaluations")
    for n, a, e, s in zip(res["fit"], res["initial"], res["estimate"], res["standard_error"], strict=True):
        print(f"  {n.ljust(width)}  {a:12.6g} -> {e:12.6g} +- {s:.3g} {res['units'][n]}")
    print(f"residual RMS {res['rms_before'] * 1e3:.3f} mm -> {res['rms_after'] * 1e3:.3f} mm")
    print(f"\nbefore:\n{res['table_before']}\nafter:\n{res['table_after']}")
    print(f"wrote {args.out}/calibration.json, calibrated.toml, table.md")
    return EXIT_OK if res["status"] == "solved" else EXIT_FAILED
