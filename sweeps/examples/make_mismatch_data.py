"""Writes the model-mismatch inputs of sweeps/examples/mismatch.toml into data/ beside this file:

- `rsm_fem_rs070.json`, `rsm_fem_rs130.json`: config/rsm_fem.json with the plant's stator
  resistance (`rsm.stator_resistance_ohm`, 0.45 ohm) scaled by 0.7 and 1.3. Only the plant
  reads that value (the controllers have their own: controller.model.stator_resistance_ohm
  and controller.pi.stator_resistance_ohm), so this is plant-side R_s mismatch.
- `greybox_fit_psi090.toml`, `greybox_fit_psi110.toml`: config/greybox_fit.toml with the
  NMPC prediction model's flux scaled by 0.9 and 1.1 (c0 and c2 of theta_d and theta_q:
  Psi = c0 g(i) atan(c1 i) + c2 i is linear in them). This is the flux mismatch of the
  NMPC's model only: the plant, the reference generator (MTPA), the EKF's flux
  pseudo-measurement and the PI's gain schedule all keep the FEM map (there is no key that
  scales the plant's flux map; see the README, "Campaigns").

Deterministic: run `python3 sweeps/examples/make_mismatch_data.py` to regenerate; the output
is byte-identical.
"""

import json
import re
from pathlib import Path

HERE = Path(__file__).resolve().parent
CONFIG = HERE.parents[1] / "config"
OUT = HERE / "data"


def main() -> None:
    OUT.mkdir(exist_ok=True)
    machine = json.loads((CONFIG / "rsm_fem.json").read_text())
    for scale, tag in ((0.7, "070"), (1.3, "130")):
        data = json.loads(json.dumps(machine))
        data["description"] = (
            f"{machine['description']} [rsm_sweeps mismatch study: plant stator resistance x {scale}]"
        )
        data["rsm"]["stator_resistance_ohm"] = machine["rsm"]["stator_resistance_ohm"] * scale
        (OUT / f"rsm_fem_rs{tag}.json").write_text(json.dumps(data, indent=1) + "\n")

    fit = (CONFIG / "greybox_fit.toml").read_text()
    for scale, tag in ((0.9, "090"), (1.1, "110")):
        def scaled(match: re.Match) -> str:
            c0, c1, c2, sigma = (float(v) for v in match.group(2).split(","))
            return f"{match.group(1)}[{c0 * scale!r}, {c1!r}, {c2 * scale!r}, {sigma!r}]"

        text = re.sub(r"^(theta_[dq] = )\[([^\]]*)\]", scaled, fit, flags=re.M)
        text = text.replace(
            "# Grey-box flux-linkage model",
            f"# rsm_sweeps mismatch study: the fit below with its flux scaled by {scale} (c0, c2).\n"
            "# Grey-box flux-linkage model",
            1,
        )
        (OUT / f"greybox_fit_psi{tag}.toml").write_text(text)


if __name__ == "__main__":
    main()
