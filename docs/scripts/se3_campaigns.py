"""SE(3) designs on the first flights of the two built-in robustness campaigns, against CHADC.

Each design (see se3_gains.py: RotorPy's gains at s times its position bandwidth, a times its
attitude bandwidth, y times that on yaw) flies the first ``--flights`` flights of
``robustness-square`` (windy) and ``robustness-square-ideal`` (the paper's square, exact
sensors); CHADC flies the same flights. Prints the status counts and the tracking RMSE
quantiles over the completed flights.

Usage: python docs/scripts/se3_campaigns.py [--flights 40] [--workers 1]
"""

import argparse
import json
import subprocess
import sys
import tempfile
from importlib import resources
from pathlib import Path

from se3_gains import design

DESIGNS = [(1.0, 1.0, 1.0), (1.5, 1.0, 0.5), (1.75, 1.0, 0.5), (2.0, 1.0, 0.5), (2.0, 1.0, 1.0)]


def _file(campaign: str, flights: int, gains: dict | None) -> str:
    text = resources.files("cadc.campaigns").joinpath(f"{campaign}.toml").read_text()
    text = text.replace("flights = 1000", f"flights = {flights}")
    ctl = "se3" if gains is not None else "chadc"
    text = text.replace('controllers = ["chadc", "hinf-integral"]', f'controllers = ["{ctl}"]')
    if gains is None:
        return text
    table = "".join(f"{k} = {list(v)}\n" for k, v in gains.items())
    head, sep, tail = text.partition("[scenario]\n")
    body = tail.replace('[scenario.inner]\ngains = "cadc"\n\n', "")  # the ideal campaign's
    first, rest = body.split("\n\n", 1)
    return f'{head}{sep}{first}\n\n[scenario.inner]\ncontroller = "se3"\n\n' \
           f"[scenario.inner.se3]\n{table}\n{rest}"  # fmt: skip


def _m(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--flights", type=int, default=40)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    print("| campaign | inner loop | completed | diverged | beyond_authority | "
          "tracking RMSE p50 / p90 [m] |\n|---|---|---|---|---|---|")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        for campaign in ("robustness-square", "robustness-square-ideal"):
            runs = [("chadc", None)] + [
                (f"se3 s={s:g} a={a:g} yaw={y:g}", design(s, a, y).model_dump())
                for s, a, y in DESIGNS
            ]
            for i, (label, gains) in enumerate(runs):
                path = Path(tmp) / f"{campaign}-{i}.toml"
                path.write_text(_file(campaign, args.flights, gains))
                out = Path(tmp) / f"out-{campaign}-{i}"
                cli = [sys.executable, "-c", "from cadc.cli import app; app()"]
                subprocess.run(
                    [
                        *cli,
                        "campaign",
                        str(path),
                        "--workers",
                        str(args.workers),
                        "--out",
                        str(out),
                    ],
                    check=True,
                    capture_output=True,
                )
                summary = json.loads((out / "summary.json").read_text())
                (c,) = summary["controllers"].values()
                st, q = c["status"], c["metrics"]["tracking_rmse_m"]
                print(f"| {campaign} | {label} | {st.get('completed', 0)} | "
                      f"{st.get('diverged', 0)} | {st.get('beyond_authority', 0)} | "
                      f"{_m(q['p50'])} / {_m(q['p90'])} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
