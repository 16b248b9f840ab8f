"""The files of ``identify`` and ``excitation``, rendered in memory, then written together.

Every output is rendered first (file name -> text or bytes; figures as PNG bytes), so that
nothing is written when any part fails; :func:`write_files` then writes them as one folder,
``report.json`` last (a folder with a report.json holds a complete result).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import yaml

from prs3opt.config import RobotConfig
from prs3opt.exceptions import Prs3Error
from prs3opt.identification.excitation import Excitation
from prs3opt.identification.workflow import Identification
from prs3opt.io import json_text, write_folder
from prs3opt.outputs import plan_tables

__all__ = ["robot_yaml", "identification_files", "excitation_files", "write_files"]


def _png(fig) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def robot_yaml(ident: Identification) -> str:
    """The identified robot file (the schema of ``configs/robot/``), with a header comment."""
    cfg = ident.robot
    kept = ", ".join(ident.fit.unexcited) or "none"
    header = (
        f"# Robot {cfg.name}: identified by `prs3opt identify` from {ident.log.source}\n"
        f"# ({ident.log.t.size} rows at {ident.log.rate:g} Hz) on the nominal robot"
        f" {ident.nominal.name}.\n"
        f"# Kept at their nominal values (not excited by the log): {kept}.\n"
        "# The reflected inertia is written as motor and screw inertias in their nominal ratio.\n"
        "# SI units: m, kg, kg m^2, N, N s/m, s, Hz; geometry and limits are the nominal robot's.\n"
    )
    text = header + yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)
    back = RobotConfig.model_validate(yaml.safe_load(text))
    if back != cfg:
        raise Prs3Error("the identified robot file does not read back as written")
    return text


def identification_files(ident: Identification, *, figures: bool = True
                         ) -> dict[str, str | bytes]:
    """robot.yaml, report.json and the figures of an identification, in memory."""
    from prs3opt.identification import plots

    files: dict[str, str | bytes] = {"robot.yaml": robot_yaml(ident)}
    if figures:
        files["thrust.png"] = _png(plots.plot_thrust_fit(ident))
        files["residuals.png"] = _png(plots.plot_residuals(ident))
        files["parameters.png"] = _png(plots.plot_parameters(ident))
    files["report.json"] = json_text(ident.report())
    return files


def _tables(rp: Any) -> dict[str, bytes]:
    """plan.csv and setpoints.csv as every command writes them
    (:func:`prs3opt.outputs.plan_tables`: :data:`prs3opt.tables.DIGITS` significant digits,
    the limited columns checked again as rounded)."""
    out = {}
    for name, write in plan_tables(rp.plan.dense, rp.setpoints, rp.plan.problem, "csv").items():
        buf = io.BytesIO()
        write(buf)
        out[name] = buf.getvalue()
    return out


def excitation_files(exc: Excitation, *, figures: bool = True) -> dict[str, str | bytes]:
    """plan.csv, setpoints.csv, report.json and the figures of an excitation, in memory.

    Raises
    ------
    VerificationError
        A value of the tables rounded to :data:`prs3opt.tables.DIGITS` digits would pass a
        limit (nothing is written).
    """
    files: dict[str, str | bytes] = dict(_tables(exc.plan))
    if figures:
        from prs3opt.identification import plots
        from prs3opt.plan_plots import plan_figures

        for name, fig in plan_figures(exc.plan.plan).items():
            files[f"{name}.png"] = _png(fig)
        files["excitation.png"] = _png(plots.plot_excitation(exc))
    files["report.json"] = json_text(exc.report())
    return files


def write_files(files: dict[str, str | bytes], out_dir: str | Path, *,
                command: str = "identify") -> dict[str, Path]:
    """Write rendered files as the whole folder ``out_dir`` (:func:`prs3opt.io.write_folder`:
    a staging folder swapped in one rename, ``report.json`` last).

    Returns
    -------
    dict of str to Path
        The files written, by name.
    """
    data = {name: c if isinstance(c, bytes) else c.encode("utf-8") for name, c in files.items()}
    return write_folder(out_dir, data, command=command)
