"""Programmes: sessions over days or weeks whose range of motion and speed progress.

A programme file (``configs/programmes/*.yaml``, therapist units) takes a session as its
template and repeats it ``weeks * sessions_per_week`` times. In session n (counted from 0)
every end range of every *movement* item of the template is::

    range_n = min(start * range_0 + n * range_step, working_limit - limit_margin)

and its speed ``speed_n = min(speed_0 + n * speed_step, speed_max)``, with range_0 and
speed_0 the template's, ``working_limit`` the patient's working range in that direction
(anatomical range times the working fraction, :meth:`PatientConfig.angle_bounds`) and
``speed_max`` the programme's (default the session's speed limit). A range or speed that
the progression would take beyond its cap is clipped, and the clipping is written into the
session's notes, which every report shows as a warning. Exercise-file items of the template
are repeated unchanged (their ranges are the file's).

Example file::

    name: three_weeks
    session: default            # the template: configs/sessions/default.yaml
    weeks: 3
    sessions_per_week: 3
    start_percent: 60           # the first session at 60 % of the template's ranges
    range_step_deg: 2           # +2 deg per session on every end range
    speed_step_deg_s: 1         # +1 deg/s per session
    speed_max_deg_s: 30
    limit_margin_deg: 0.5       # stay 0.5 deg inside the patient's working range
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from prs3opt.config import (
    Count,
    Name,
    Number,
    PatientConfig,
    Ref,
    Text,
    expect_kind,
    load_patient_config,
    load_robot_config,
    read_yaml,
    resolve_config,
    validate_model,
)
from prs3opt.exceptions import ConfigError, InfeasiblePlan
from prs3opt.exercise import LimitOverrides, check_tightens, combine_overrides
from prs3opt.session_config import SessionConfig, load_session
from prs3opt.units import DEG, SPEED_MAX, to_deg, to_si

__all__ = [
    "ProgrammeConfig",
    "ProgrammeSession",
    "Programme",
    "load_programme",
    "programme_from_dict",
    "working_limits",
    "plan_programme",
    "programme_figure",
]

#: Largest progression of an end range per session, and largest margin, rad (10 deg: the
#: default patient's whole dorsiflexion working range is 16 deg; a step of 10 "rad" is one
#: in degrees).
STEP_MAX = 10.0 * DEG
#: Largest progression of a speed per session, rad/s (30 deg/s).
SPEED_STEP_MAX = 30.0 * DEG


class ProgrammeConfig(BaseModel):
    """A programme: a template session repeated with progressing ranges and speeds (SI)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    name: Name = "programme"
    description: Text = ""
    session: Ref
    """The template session (name under configs/sessions or path)."""
    patient: Ref | None = None
    """Patient (default the session's)."""
    weeks: Annotated[Count, Field(ge=1, le=104)] = 1
    """Number of weeks."""
    sessions_per_week: Annotated[Count, Field(ge=1, le=14)] = 3
    """Sessions per week."""
    start: Annotated[Number, Field(gt=0, le=1)] = 1.0
    """First session's ranges as a fraction of the template's (file: ``start_percent``)."""
    range_step: Annotated[Number, Field(ge=0, le=STEP_MAX)] = 0.0
    """Growth of every end range per session, rad (file: ``range_step_deg``)."""
    speed_step: Annotated[Number, Field(ge=0, le=SPEED_STEP_MAX)] = 0.0
    """Growth of every movement's speed per session, rad/s (file: ``speed_step_deg_s``)."""
    speed_max: Annotated[Number, Field(gt=0, le=SPEED_MAX)] | None = None
    """Largest movement speed, rad/s (file: ``speed_max_deg_s``; default the session's
    speed limit, or no cap beyond the robot's own limits)."""
    limit_margin: Annotated[Number, Field(ge=0, le=STEP_MAX)] = 0.5 * DEG
    """Distance kept inside the patient's working range, rad (file: ``limit_margin_deg``)."""
    limits: LimitOverrides = LimitOverrides()
    """Limits for every session (as a session's ``limits:``); they may only tighten the
    robot's, and where the template session gives one too, the stricter holds."""
    source: str = Field(default="<memory>", exclude=True)


@dataclass(frozen=True)
class ProgrammeSession:
    """One session of a programme.

    Attributes
    ----------
    index : int
        0-based number of the session in the programme.
    week, number : int
        1-based week and session within the week.
    config : SessionConfig
        The session, with the progressed ranges and speeds (and the notes of any clipping).
    ranges : list of dict
        Per item of the template: the end range in each direction, rad (movements only;
        empty for exercise-file items).
    speeds : list of float or None
        Per item: the movement's speed, rad/s.
    clipped : list of str
        What was clipped, in plain words.
    """

    index: int
    week: int
    number: int
    config: SessionConfig
    ranges: list[dict[str, float]] = field(default_factory=list)
    speeds: list[float | None] = field(default_factory=list)
    clipped: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        """``week 2, session 3``."""
        return f"week {self.week}, session {self.number}"


def working_limits(patient: PatientConfig) -> dict[str, float]:
    """The patient's working limit in each anatomical direction, rad (all positive)."""
    return patient.working_limits()


@dataclass(frozen=True)
class Programme:
    """A loaded programme: its config, the template session and the patient."""

    config: ProgrammeConfig
    template: SessionConfig
    patient: PatientConfig

    @property
    def count(self) -> int:
        """Number of sessions."""
        return self.config.weeks * self.config.sessions_per_week

    def speed_cap(self) -> float | None:
        """The largest movement speed, rad/s."""
        return self.config.speed_max or self.template.speed_limit

    def sessions(self) -> list[ProgrammeSession]:
        """Every session of the programme, progressed and clipped (nothing is planned)."""
        c = self.config
        caps = {k: v - c.limit_margin for k, v in working_limits(self.patient).items()}
        vmax = self.speed_cap()
        out = []
        for n in range(self.count):
            week, number = divmod(n, c.sessions_per_week)
            label = f"week {week + 1}, session {number + 1}"
            items, ranges, speeds, clipped = [], [], [], []
            for k, item in enumerate(self.template.items):
                if item.movement is None:
                    items.append(item)
                    ranges.append({})
                    speeds.append(None)
                    continue
                upd: dict[str, Any] = {}
                rng: dict[str, float] = {}
                for direction, r0 in item.ranges().items():
                    if r0 <= 0:
                        continue
                    want = c.start * r0 + n * c.range_step
                    cap = max(caps[direction], 0.0)
                    got = min(want, cap)
                    if want > cap + 1e-12:
                        clipped.append(
                            f"{label}: the {direction} of item {k + 1} ({item.label()}) is"
                            f" clipped to {to_deg(got):.1f} deg, the patient's working limit"
                            f" of {to_deg(caps[direction] + c.limit_margin):.1f} deg less"
                            f" {to_deg(c.limit_margin):.1f} deg (the programme would reach"
                            f" {to_deg(want):.1f} deg).")
                    upd[direction] = got
                    rng[direction] = got
                v = float(item.speed or 0.0) + n * c.speed_step
                if vmax is not None and v > vmax + 1e-12:
                    clipped.append(
                        f"{label}: the speed of item {k + 1} ({item.label()}) is clipped to"
                        f" {to_deg(vmax):.1f} deg/s (the programme would reach"
                        f" {to_deg(v):.1f} deg/s).")
                    v = vmax
                upd["speed"] = v
                items.append(item.model_copy(update=upd))
                ranges.append(rng)
                speeds.append(v)
            limits = LimitOverrides.model_validate(combine_overrides(
                self.template.limits.overrides(), c.limits.overrides()))
            cfg = self.template.model_copy(update={
                "name": f"{c.name} {label}", "items": items, "limits": limits,
                "patient": self.patient.source,
                "description": f"{c.name}: {label} of {self.count}."
                               + (f" {self.template.description}" if self.template.description
                                  else ""),
                "notes": list(self.template.notes) + clipped})
            SessionConfig.model_validate(cfg.model_dump())  # the progressed session is valid
            out.append(ProgrammeSession(n, week + 1, number + 1, cfg, ranges, speeds, clipped))
        return out

    def table(self) -> list[dict[str, Any]]:
        """One row per session, item and direction: range (deg), speed (deg/s), clipped."""
        rows = []
        for s in self.sessions():
            for k, (rng, v) in enumerate(zip(s.ranges, s.speeds, strict=True)):
                for direction, r in rng.items():
                    rows.append({
                        "session": s.index + 1, "week": s.week, "number": s.number,
                        "item": k + 1, "name": self.template.items[k].label(),
                        "direction": direction, "range_deg": to_deg(r),
                        "working_limit_deg": to_deg(working_limits(self.patient)[direction]),
                        "speed_deg_s": None if v is None else to_deg(v),
                        "clipped": any(f"the {direction} of item {k + 1} " in c
                                       for c in s.clipped)})
        return rows


def _from_dict(data: dict[str, Any], file: str
               ) -> tuple[ProgrammeConfig, dict[str, tuple[str, float, str]]]:
    si, renamed = to_si(data, file=file, context="programme")
    cfg = validate_model(ProgrammeConfig, si, file=file, renamed=renamed, units=True)
    return cfg.model_copy(update={"source": file}), renamed


def programme_from_dict(data: dict[str, Any], *, file: str = "<memory>") -> ProgrammeConfig:
    """Validate a programme mapping in the units of a programme file (``_deg``, ``_deg_s``,
    ``_percent``).

    Raises
    ------
    ConfigError
        Naming the key as written, the value in the file's unit and what is allowed.
    """
    return _from_dict(data, file)[0]


def load_programme(ref: str | Path | ProgrammeConfig) -> Programme:
    """Load a programme file (or a name under ``configs/programmes``) with its session and
    patient.

    Raises
    ------
    ConfigError
        On an invalid programme, session or patient file, or a limit that would loosen the
        robot's.
    """
    renamed: dict[str, tuple[str, float, str]] = {}
    if isinstance(ref, ProgrammeConfig):
        cfg = ref
    else:
        path = resolve_config(ref, "programmes")
        data = read_yaml(path)
        expect_kind(data, "programme", str(path))
        data.setdefault("name", path.stem)
        cfg, renamed = _from_dict(data, str(path))
    folder = None if cfg.source == "<memory>" else Path(cfg.source).parent
    try:
        template = load_session(resolve_config(cfg.session, "sessions", relative_to=folder))
    except ConfigError as exc:
        raise ConfigError(f"{cfg.source}: session: {exc}") from None
    try:
        ppath = (resolve_config(cfg.patient, "patients", relative_to=folder)
                 if cfg.patient is not None else template.patient_path())
        patient = load_patient_config(ppath)
    except ConfigError as exc:
        raise ConfigError(f"{cfg.source}: patient: {exc}") from None
    robot = load_robot_config(template.robot_path())
    check_tightens(cfg.limits.overrides(), robot.limits, file=cfg.source,
                   robot_file=robot.source,
                   renamed={k.removeprefix("limits."): v for k, v in renamed.items()
                            if k.startswith("limits.")})
    return Programme(cfg, template, patient)


def plan_programme(programme: Programme | str | Path, *, which: list[int] | None = None,
                   intervals: int | None = None, progress: bool = True
                   ) -> list[tuple[ProgrammeSession, Any]]:
    """Plan sessions of a programme (all, or the 0-based indices in ``which``).

    Returns a list of (ProgrammeSession, SessionPlan). For many sessions in parallel use
    :func:`prs3opt.batch.plan_batch` with the sessions' configs.
    """
    from prs3opt.session import plan_session

    prog = programme if isinstance(programme, Programme) else load_programme(programme)
    sessions = prog.sessions()
    chosen = sessions if which is None else [sessions[i] for i in which]
    out = []
    for s in chosen:
        try:
            out.append((s, plan_session(s.config, intervals=intervals, progress=progress)))
        except InfeasiblePlan as exc:  # the session in the programme, then its item
            raise InfeasiblePlan(
                f"{prog.config.source}: session {s.index + 1} (week {s.week}, session"
                f" {s.number}): {exc}", limit=exc.limit, required=exc.required,
                suggestions=exc.suggestions, details={**exc.details, "session": s.index}
            ) from None
    return out


def programme_figure(programme: Programme, ax=None):
    """End range (deg) of every item over the sessions, one panel per anatomical direction,
    with the patient's working limit; sessions whose range was clipped are marked.

    ``ax`` is None or a sequence of four axes (dorsiflexion, plantarflexion, inversion,
    eversion).
    """
    import matplotlib.pyplot as plt

    from prs3opt.report_text import DIRECTIONS as directions
    from prs3opt.report_text import PLAIN as words

    if ax is None:
        fig, grid = plt.subplots(2, 2, figsize=(8, 5.4), sharex=True, layout="constrained")
        axes = list(grid.ravel())
    else:
        axes = list(ax)
        fig = axes[0].figure
    rows = programme.table()
    items = sorted({(r["item"], r["name"]) for r in rows})
    for a, direction in zip(axes, directions, strict=True):
        sel = [r for r in rows if r["direction"] == direction]
        for item, name in items:
            mine = [r for r in sel if r["item"] == item]
            if not mine:
                continue
            colour = f"C{(item - 1) % 10}"
            a.plot([r["session"] for r in mine], [r["range_deg"] for r in mine], "o-", ms=3,
                   color=colour, label=f"item {item}: {name}")
            hit = [r for r in mine if r["clipped"]]
            a.plot([r["session"] for r in hit], [r["range_deg"] for r in hit], "x", ms=6,
                   color="k", label="clipped to the working limit less the margin")
        limit = next((r["working_limit_deg"] for r in sel), None)
        if limit is not None:
            a.axhline(limit, color="C3", ls="--", lw=1.1, label="patient's working limit")
            a.set_ylim(0.0, 1.12 * limit)
        a.set_title(words[direction], fontsize=9)
        a.grid(True, alpha=0.3)
    for a in axes[2:]:
        a.set_xlabel("session")
    for a in axes[::2]:
        a.set_ylabel("end range [deg]")
    handles: dict[str, Any] = {}
    for a in axes:
        for h, label in zip(*a.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, h)
    fig.legend(handles.values(), handles.keys(), loc="outside lower center", ncol=2,
               fontsize=7, frameon=False)
    fig.suptitle(f"{programme.config.name}: end range per session, {programme.patient.name}"
                 f" ({programme.patient.side} foot)", fontsize=10)
    return fig
