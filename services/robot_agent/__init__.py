"""The robot agent (design §3): detection, wind estimate, behaviours, potential field, Track-Out methods.

Public: ``Agent`` (the pure per-robot core), ``AgentStep``, ``AgentParams`` and ``ParamError``.
The Zenoh shell is ``services.robot_agent.service`` (``python -m services.robot_agent --robots 0-3``).

The core, per cycle (docs/contracts.md)::

    agent = Agent(run_started, robot, AgentParams.from_params(request.params, method), rng, db)
    queries = agent.reads_for(obs)                 # pure; [] unless a Track-Out starts/ends
    out = agent.step(obs, {q: store.near(db, q.x, q.y, q.r, k=obs.k) for q in queries})
    if out.writes: store.write(db, out.writes)     # the new VT + Eq. 7 deltas, one batch
    out.command, out.events                        # Command; BehaviourEvent / TrackOutRecord
    agent.finish(k)                                # at the run's end: a "cut" record if mid-Track-Out

Modules: ``params`` (every parameter and its wire name), ``detection`` (Eq. 8), ``wind_estimate``
(absolute wind, 2 s average), ``perception`` (pose, wind, detection, other robots), ``behaviours``
(the machine and T_L), ``casting`` (Eq. 11 in the wind frame), ``apf`` (Ge and Cui 2002),
``motion`` (rotate then drive), ``pilot`` (goals to commands), ``events`` (records), ``trackout``
(BUS Eq. 1, rBUS Eq. 9), ``vtf`` (Eq. 5, 6, 3, 7), ``methods`` (the Track-Out methods as
plug-ins: interface, one module per method, registry), ``agent`` (the core), ``service`` (the
shell). docs/robot_agent.md describes them and how to add a method.

Run parameters (``RunRequest.params``; design §3.6 names, units in the name where physical):
``lambda`` 18, ``delta`` 0.5, ``epsilon`` 0.01, ``gamma`` 0.9, ``alpha`` 0.5, ``M`` 8,
``beta_bar_deg`` 90, ``N`` 200, ``min_nearby`` M (1 for vtf+ / cvtf+), ``sector_apex`` "start"
(or "query"), ``store_failures`` false, ``bus_bias_deg`` 10, ``detection_margin`` 4.0 (ADC
counts), ``v_max_m_s`` 0.15, ``turn_rate_deg_s`` 30, ``d_th_m`` 0.45, ``vt_radius_m`` 0.45, ``success_before_lambda`` false, ``d_big_m`` 4, ``d_ss_m``
0.8, ``robot_radius_m`` 0.15, ``goal_tol_m`` 0.1, ``wind_samples`` 4. The cycle length and the
time limit come from the run (``RunStarted.cycle_s``, ``RunRequest.time_limit_s``).
"""

from services.robot_agent.agent import Agent, AgentStep
from services.robot_agent.params import AgentParams, ParamError

__all__ = ["Agent", "AgentParams", "AgentStep", "ParamError"]
