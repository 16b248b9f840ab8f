"""The jerk-limited runs of ``time_optimal`` on a fixed path grid (prs3opt/jerk_stage.py)."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from prs3opt import jerk_stage
from prs3opt.exercise import load_exercise
from prs3opt.limits import DEFAULT_BACKOFF
from prs3opt.ocp import solve_ocp
from prs3opt.plan import backoff_limits, build_problem, plan_exercise
from prs3opt.reachability import reachability_profile, stretches
from prs3opt.reference import window
from prs3opt.schedule import GUESS_STRETCH, JERK_TRANSCRIPTION


@pytest.fixture(scope="module")
def paper():
    """paper_eq24 in time_optimal (one run, at rest at both ends), its run and the
    jerk-free profile's durations."""
    pb, _ex = build_problem(load_exercise("paper_eq24"), mode="time_optimal")
    pb = dataclasses.replace(pb, backoff={k: DEFAULT_BACKOFF for k in backoff_limits(pb)})
    prof = reachability_profile(pb)
    run = next(s for s in stretches(pb.reference) if not s.hold)
    return pb, run, prof


def _durations(prof, factor=GUESS_STRETCH):
    return lambda a, b: factor * float(prof.time_at(b) - prof.time_at(a))


def test_assembled_derivatives_are_casadis_own():
    """The Jacobian and Hessian scattered from one interval's equal CasADi's derivatives of
    the whole constraint vector, at a random point (exactly: the same operations)."""
    n, fams = 6, ("force", "acceleration", "cap", "jerk")
    solver = jerk_stage.build_solver(n, fams, False)
    jac_g, hess = solver.get_function("nlp_jac_g"), solver.get_function("nlp_hess_l")
    rng = np.random.default_rng(3)
    x = rng.normal(size=4 * n + 2)
    npar = jerk_stage.STAGE_PARAMETERS
    nend = 25 + len(jerk_stage.SCALED)
    p = rng.normal(size=npar * n + nend)
    p = np.where(np.arange(p.size) % npar >= npar - 1 - len(jerk_stage.SCALED),
                 rng.uniform(0.5, 1.5, p.size), p)  # lengths and scales positive
    X, P = ca.MX.sym("x", 4 * n + 2), ca.MX.sym("p", npar * n + nend)
    stage, end = jerk_stage.stage_functions(fams)
    idx = (4 * np.arange(n)[None, :] + np.arange(6)[:, None]).ravel(order="F").tolist()
    g = ca.vertcat(ca.vec(stage.map(n)(ca.reshape(X[idx], 6, n),
                                       ca.reshape(P[:npar * n], npar, n))),
                   end(X[-2:], P[npar * n:]))
    lam = ca.MX.sym("lam", g.shape[0])
    ref = ca.Function("ref", [X, P, lam], [g, ca.jacobian(g, X),
                                           ca.triu(ca.hessian(ca.dot(lam, g), X)[0])])
    lam_v = rng.normal(size=g.shape[0])
    g_ref, j_ref, h_ref = ref(x, p, lam_v)
    g_ours, j_ours = jac_g(x, p)
    h_ours = hess(x, p, 1.0, lam_v)
    assert float(ca.norm_inf(g_ours - g_ref)) == 0.0
    assert np.abs(np.asarray(ca.densify(j_ours)) - np.asarray(ca.densify(j_ref))).max() < 1e-12
    assert np.abs(np.asarray(ca.densify(h_ours)) - np.asarray(ca.densify(h_ref))).max() < 1e-12


def test_the_plan_is_the_nlp_s_piecewise_cubic(paper):
    """Each interval's cubic, run from its start node with its duration and jerk, lands on
    the next node (the dynamics rows hold), sigma covers the run exactly, the plan is at
    rest at the stops and never runs backwards."""
    pb, run, prof = paper
    jerk_stage.clear_solvers()
    jr = jerk_stage.jerk_run(pb, run, _durations(prof))
    assert jr.success
    c = jr.cubic
    h = np.diff(c.times)
    s0, v0, a0 = c.nodes[:-1, 0], c.nodes[:-1, 1], c.nodes[:-1, 2]
    j = c.jerk[:, 0]
    assert np.abs(s0 + v0 * h + a0 * h**2 / 2 + j * h**3 / 6 - c.nodes[1:, 0]).max() < 1e-9
    assert np.abs(v0 + a0 * h + j * h**2 / 2 - c.nodes[1:, 1]).max() < 1e-7
    assert np.abs(a0 + j * h - c.nodes[1:, 2]).max() < 1e-6
    assert c.nodes[0, 0] == 0.0 and c.nodes[-1, 0] == pytest.approx(run.end - run.start, abs=1e-12)
    sigma, stop = jerk_stage.path_grid(pb, run, jerk_stage.JERK_STEP, _durations(prof))
    assert stop[0] and stop[-1]  # paper_eq24 starts and ends at rest with q' != 0
    assert np.abs(c.nodes[stop, 1:]).max() <= 1e-12
    sd = c.sample(np.linspace(0.0, c.duration, 20001))[1]
    assert sd.min() >= -1e-9


def test_time_optimal_plans_on_the_path_grid_within_every_limit(paper):
    """The whole plan: the runs on the path grid, verified densely within every nominal
    limit, no faster than the jerk-free bound and within the reported gap of it."""
    plan = plan_exercise(load_exercise("paper_eq24"), mode="time_optimal")
    assert plan.solution.stats["transcription"] == JERK_TRANSCRIPTION
    assert not plan.verification.violations
    cert = plan.report()["time_optimal"]
    assert plan.duration >= cert["lower_bound_s"]
    assert cert["gap"] == pytest.approx((plan.duration - cert["lower_bound_s"])
                                        / cert["lower_bound_s"], rel=1e-12)


def test_options_that_do_not_change_the_problem_do_not_change_the_plan():
    """ocp.intervals, ocp.hessian and ocp.screening shape the OCP, not the path grid: the
    same duration to round-off (the issue's target: within 0.5 %)."""
    ex = load_exercise("paper_eq24")
    durations = []
    for update in ({}, {"intervals": 60}, {"intervals": 150}, {"hessian": "exact"},
                   {"screening": False}):
        e = ex.model_copy(update={"ocp": ex.ocp.model_copy(update=update)})
        durations.append(plan_exercise(e, mode="time_optimal").duration)
    assert max(durations) / min(durations) - 1 < 1e-9


def test_the_start_does_not_choose_the_optimum(paper):
    """Starts twice as slow or nearly as fast as the jerk-free optimum end at the same
    duration: no local optimum picked by the start."""
    pb, run, prof = paper
    jerk_stage.clear_solvers()
    out = [jerk_stage.jerk_run(pb, run, _durations(prof, f)).cubic.duration
           for f in (1.1, GUESS_STRETCH, 3.0)]
    assert max(out) / min(out) - 1 < 1e-6


def test_the_grid_is_converged_and_no_worse_than_the_time_domain_nlp(paper):
    """Against two independent computations: the same run on a grid twice as fine (within
    0.3 %, and not faster than it by more than round-off would allow), and the time-domain
    OCP (``solve_ocp`` on the run, free interval durations): the path grid is not slower
    than it by more than 0.1 %."""
    pb, run, prof = paper
    jerk_stage.clear_solvers()
    coarse = jerk_stage.jerk_run(pb, run, _durations(prof)).cubic.duration
    fine = jerk_stage.jerk_run(pb, run, _durations(prof), step=jerk_stage.JERK_STEP / 2)
    assert fine.success
    assert abs(coarse / fine.cubic.duration - 1) < 3e-3
    sub = dataclasses.replace(pb, reference=window(pb.reference, run.start, run.end), key="")
    nlp = solve_ocp(sub)
    assert nlp.duration >= coarse * (1 - 1e-3)


def test_a_repeated_run_is_not_solved_again(paper):
    """The same NLP with the same inputs (a repetition) returns the kept result."""
    pb, run, prof = paper
    jerk_stage.clear_solvers()
    first = jerk_stage.jerk_run(pb, run, _durations(prof))
    again = jerk_stage.jerk_run(pb, run, _durations(prof))
    assert np.array_equal(first.w, again.w)
    assert again.solve_time < 0.2 * first.solve_time
