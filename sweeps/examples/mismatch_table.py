"""The README's table of the mismatch study (sweeps/examples/mismatch.toml) from its results
file: one mismatch at a time (every other axis nominal, u_dc 556 V), per controller and
scenario: "RMS current error [A] / steady error of the worst torque step after the spin-up
segment (`steps[1:].steady_error_a`) [A] / steps of 8 that did not settle (`reached = false`)".

    python3 sweeps/examples/mismatch_table.py mismatch-results.jsonl
"""

import json
import sys

RS = {"rsm_fem.json": 1.0}
FLUX = {"greybox_fit.toml": 1.0}
for tag, scale in (("070", 0.7), ("130", 1.3)):
    RS[f"../sweeps/examples/data/rsm_fem_rs{tag}.json"] = scale
for tag, scale in (("090", 0.9), ("110", 1.1)):
    FLUX[f"../sweeps/examples/data/greybox_fit_psi{tag}.toml"] = scale
NOMINAL = (1.0, 1.0, 0.0, 0.0, 556.0)
CASES = [
    ("nominal", None, None),
    ("u_dc x 0.9 (500 V)", 4, 500.4),
    ("u_dc x 1.1 (612 V)", 4, 611.6),
    ("plant R_s x 0.7", 0, 0.7),
    ("plant R_s x 1.3", 0, 1.3),
    ("NMPC model flux x 0.9", 1, 0.9),
    ("NMPC model flux x 1.1", 1, 1.1),
    ("phase-a gain error +3 %", 2, 0.03),
    ("phase-a offset +0.5 A", 3, 0.5),
]
COLUMNS = [(c, s) for c in ("nmpc", "pi") for s in ("paper-157", "paper-165")]


def levels(result: dict) -> tuple:
    o = result["overrides"]
    return (
        RS[o["machine.data_file"]],
        FLUX[o["controller.model.flux_fit_file"]],
        o["plant.sensors.current_gain_error[0]"],
        o["plant.sensors.current_offset_a[0]"],
        o["plant.dc_link.supply_voltage_v"],
    )


def main(path: str) -> None:
    results = [json.loads(line) for line in open(path)]
    print("| one mismatch, the rest nominal | "
          + " | ".join(f"{c.upper()} {s}" for c, s in COLUMNS) + " |")
    print("|---|" + "---|" * len(COLUMNS))
    for name, axis, value in CASES:
        want = NOMINAL if axis is None else tuple(
            value if i == axis else NOMINAL[i] for i in range(len(NOMINAL)))
        cells = []
        for controller, scenario in COLUMNS:
            rows = [r for r in results if r["ok"]
                    and r["overrides"]["controller.kind"] == controller
                    and r["overrides"]["run.scenario"] == scenario
                    and levels(r) == want]
            assert len(rows) == 1, (name, controller, scenario, len(rows))
            m = rows[0]["metrics"]
            steps = m["steps"][1:]  # after the spin-up segment
            worst = max(s["steady_error_a"] for s in steps)
            unsettled = sum(not s["reached"] for s in steps)
            cells.append(f"{m['rms_current_error_a']:.2f} / {worst:.3f} / {unsettled}")
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1])
