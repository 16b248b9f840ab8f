"""How far the patient's ankle centre moves in the shipped exercises, and what a lab can change.

Plans each shipped exercise (``shaped``, the default patient's load) about the platform centre
and about the ankle (``pivot: ankle``), for the default ankle centre (80 mm above the
platform centre) and for other placements of the foot (a lower foot plate, the foot further
forward or back), and prints the ankle misalignment of each plan (report.json's
``ankle_misalignment``: largest, horizontal and vertical parts, mm). docs/ankle.md quotes its
output. Run from the repository: ``.venv/bin/python scripts/ankle_alignment.py``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from prs3opt.config import CONFIG_DIR
from prs3opt.exercise import load_exercise
from prs3opt.plan import plan_exercise

EXERCISES = ("circumduction", "dorsiflexion_plantarflexion", "inversion_eversion")
#: (label, ankle centre in the platform frame, m)
CENTRES = (
    ("default: 80 mm above the centre", (0.0, 0.0, 0.08)),
    ("foot plate 20 mm lower", (0.0, 0.0, 0.06)),
    ("foot plate 40 mm lower", (0.0, 0.0, 0.04)),
    ("ankle 40 mm forward", (0.04, 0.0, 0.08)),
    ("ankle 75 mm back", (-0.075, 0.0, 0.08)),
)


def _patient(folder: Path, centre: tuple[float, float, float]) -> Path:
    text = (CONFIG_DIR / "patients" / "default.yaml").read_text()
    line = next(s for s in text.splitlines() if s.strip().startswith("centre:"))
    path = folder / f"patient_{'_'.join(f'{v:g}' for v in centre)}.yaml"
    path.write_text(text.replace(line, f"  centre: [{centre[0]}, {centre[1]}, {centre[2]}]"))
    return path


def main() -> int:
    """Print the table (mm)."""
    with tempfile.TemporaryDirectory() as tmp:
        print("| exercise | ankle centre | pivot | largest [mm] | horizontal [mm] |"
              " vertical [mm] |")
        print("| --- | --- | --- | --- | --- | --- |")
        for name in EXERCISES:
            for label, centre in CENTRES:
                patient = str(_patient(Path(tmp), centre))
                for pivot in ("platform", "ankle"):
                    ex = load_exercise(name).model_copy(update={"patient": patient,
                                                                "pivot": pivot})
                    a = plan_exercise(ex).report()["ankle_misalignment"]
                    print(f"| {name} | {label} | {pivot} | {1e3 * a['max']:.1f} |"
                          f" {1e3 * a['horizontal']['max']:.1f} |"
                          f" {1e3 * a['vertical']['max']:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
