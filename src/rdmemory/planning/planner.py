"""Planning to goal relations with the relational dynamics model and CEM.

The planner starts from the memory-augmented state of an ``ObjectMemory`` (DOOM / LOOM / Baseline /
no-memory), so hidden objects can be goal arguments. Its cost closure rolls every CEM candidate out through
the latent dynamics delta_l in one batched pass per step and scores the goal relations decoded by D_r at the
end of the plan (binary cross entropy against the goal's truth values, floored at ``goal_confidence``, plus a
small ``move_cost`` on placements away from the middle of the workspace). The paper's heuristic is a
feasibility cost: acting on an object predicted to be inside another is refused at step 0 and penalised
at later steps. So is a step that D_p predicts takes its object farther out of the reach box (the workspace
grown by ``reach_margin``; not in the paper), and, given a ``push_reach`` closure from the caller (the planner
knows nothing of the arm), a push whose stroke from the object's predicted centre the arm cannot follow; given
the table top's extent (``PlannerConfig.table_xy``), a step D_p predicts brings its object to the top's edge.
Horizons grow from ``fewest_steps`` until the predicted goal holds (all literals past 0.5).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import torch

from rdmemory.models.memory import ObjectMemory
from rdmemory.models.relational import RelationalDynamics
from rdmemory.planning.cem import CEMConfig, Plans, cem
from rdmemory.planning.goals import Goal
from rdmemory.vocabulary import ASIDE_PUSH, EDGE_PUSH_MAX, RANDOM_PUSH, WORKSPACE, Skill, relation_index

INSIDE = relation_index("inside")
# push_reach(centre (N, 2), direction (N,), length (N,)) -> (N,) metres by which the arm would go out of its reach
# on the stroke of each push (0: it can follow it); e.g. ``sim.skills.push_out_of_reach``.
PushReach = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
# Skill parameters as the simulator takes them (P = 2): push (direction rad, length m), place / dump (x, y),
# bounded by what the training data holds. Past it the model extrapolates and CEM exploits that: with x up
# to 0.70 and pushes up to 0.22 m, plans piled up on those bounds (pick-and-dump at x = 0.70 is out of reach).
PARAM_LOW = np.array([[-np.pi, RANDOM_PUSH[0]], [WORKSPACE[0], WORKSPACE[2]], [WORKSPACE[0], WORKSPACE[2]]])
PARAM_HIGH = np.array([[np.pi, ASIDE_PUSH[1]], [WORKSPACE[1], WORKSPACE[3]], [WORKSPACE[1], WORKSPACE[3]]])


def param_bounds(max_push: float, dump_x_min: float = WORKSPACE[0]) -> tuple[np.ndarray, np.ndarray]:
    """(PARAM_LOW, PARAM_HIGH) with pushes up to ``max_push`` m and dumps at x >= ``dump_x_min`` m: (3, 2) each."""
    low, high = PARAM_LOW.copy(), PARAM_HIGH.copy()
    high[Skill.PUSH, 1] = max_push
    low[Skill.PICK_AND_DUMP, 0] = dump_x_min
    return low, high


class GoalObjectLost(KeyError):
    """The goal names an object the model's state no longer holds (a model without memory lost it)."""

    def __str__(self) -> str:  # KeyError's own quotes the message
        return str(self.args[0]) if self.args else ""


class NothingToActOn(ValueError):
    """No (skill, object) pair is left to plan with: none in view, all predicted inside another, or excluded."""


def theta_batch(skill: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
    """Vectorised ``encode_action_params``: skill (N,), params (N, 2) -> theta (N, 3)."""
    length = params[:, 1]
    push = torch.stack([length * torch.cos(params[:, 0]), length * torch.sin(params[:, 0]), length], 1)
    place = torch.stack([params[:, 0], params[:, 1], torch.zeros_like(length)], 1)
    return torch.where((skill == Skill.PUSH).unsqueeze(1), push, place)


def inside_probability(decoder, x: torch.Tensor, actor: torch.Tensor) -> torch.Tensor:
    """Largest predicted probability that each actor is inside another slot.

    x: (B, K, W) latents; actor: (B, A) slots -> (B, A). Only the (actor, other) pairs are decoded.
    """
    b, a_n = actor.shape
    k = x.shape[1]
    a = actor.unsqueeze(-1).expand(b, a_n, k)  # (B, A, K)
    others = torch.arange(k).expand(b, a_n, k)
    p = torch.sigmoid(decoder.pairs(x, a.reshape(b, -1), others.reshape(b, -1))[..., INSIDE]).view(b, a_n, k)
    return p.masked_fill(a == others, 0.0).amax(-1)


@dataclass(frozen=True)
class PlannerConfig:
    max_horizon: int = 2
    # Plans grow past max_horizon to as many steps as the goal has literals D_r predicts unmet now (one push per
    # object for boundary(*, table)), up to this.
    horizon_limit: int = 5
    # Where no plan of as many steps as the goal has unmet literals is predicted to hold it, up to this many steps
    # more are tried (within horizon_limit): an object that needs two pushes to reach the boundary band fits no
    # plan of one step per object.
    horizon_slack: int = 0
    # Plans are also tried up to this many steps shorter than that lower bound (``fewest_steps``, at least 1),
    # before it. Where D_r predicts that one push carries another object along, a plan of the bound's length has a
    # step to spare; CEM fills it with a step that changes nothing (a placement where the object already stands),
    # and the closed loop, which executes a plan's first step only, executes it and finds the same filler again.
    shorter_horizons: int = 0
    inside_penalty: float = 10.0
    # A literal predicted at least this sure costs nothing more (1.0: plain cross entropy, which keeps paying
    # for confidence and so drives parameters to their bounds). The move cost then pulls the plan to where the
    # prediction crosses it, the edge of the region the model is sure of: at 0.9 placements into a container
    # landed 5-10 cm off its cavity, where D_r still said 0.9 (BENCHMARKS.md, "the planner's confidence floor").
    goal_confidence: float = 0.99
    # Per placement step, times its mean squared offset from the middle of the placement bounds (x, y in
    # half-ranges): among plans that reach the goal, the most central placements, which the arm reaches most
    # reliably. Pushes cost nothing here: preferring short ones made them miss (the pads start 3 cm before the
    # object, so a 5 cm push moves it ~2 cm, and most such pushes missed).
    move_cost: float = 0.05
    # Per step that D_p predicts takes its object farther than 1 cm further out of the workspace grown by
    # reach_margin (m); not for an object the goal puts on the table's boundary. Without it, a 20 cm push took
    # an object at the table's edge out of the camera's view and the arm's reach, and nothing was left to act
    # on.
    # The same penalty for a push whose stroke the caller's push_reach says the arm cannot follow (the object's
    # centre as D_p predicts it before the step). Near the table's edge the start of a push further out lies
    # beyond the arm; such pushes fail as unreachable, and without the check the reveal-boundary class planned them.
    reach_penalty: float = 10.0
    reach_margin: float = 0.08
    # Longest push (m) plans may use: the aside pushes' longest by default. The data's edge pushes go up to
    # EDGE_PUSH_MAX, and from the placement bounds about half of the objects need two 0.20 m pushes to reach the
    # boundary band, one 0.30 m push nine in ten (BENCHMARKS.md, "reveal-boundary").
    max_push: float = ASIDE_PUSH[1]
    # Nearest x (m) a dump may aim at; by default the placement bounds' own. At x = 0.32 a grasped full pitcher's
    # dump leaves its contents inside or fails as unreachable in 17 of 39 trials, from 0.36 on in 1-7 of 35-40
    # (``benchmarks/dump_reach.py``): a model that plans its dumps there gains from a higher bound, the shipped ones
    # do not (docs/planner.md).
    dump_x_min: float = WORKSPACE[0]
    # The table top the objects stand on, (x_min, x_max, y_min, y_max) in m, from the caller (the planner knows
    # nothing of the world); None: no edge check. A step that D_p predicts brings its object's centre nearer
    # than edge_margin to the top's edge, or past it, and nearer the edge than it was, pays reach_penalty: an
    # object pushed off the table is lost to every goal, and DOOM's D_r still reads boundary(o, table) at p 0.88
    # for a centre 0-3 cm past the edge, where it never holds (not in the paper; docs/planner.md). In the
    # reveal-boundary class, half the failed literals of the tuning seeds were objects pushed off the table.
    table_xy: tuple[float, float, float, float] | None = None
    edge_margin: float = 0.04
    cem: CEMConfig = CEMConfig()  # its horizon is set per try; its seed is offset by the horizon

    def __post_init__(self) -> None:
        if self.max_horizon < 1 or self.horizon_limit < self.max_horizon:
            raise ValueError(f"max_horizon must be >= 1 and horizon_limit >= max_horizon, got {self.max_horizon}, "
                             f"{self.horizon_limit}")
        if self.horizon_slack < 0:
            raise ValueError(f"horizon_slack must be >= 0, got {self.horizon_slack}")
        if self.shorter_horizons < 0:
            raise ValueError(f"shorter_horizons must be >= 0, got {self.shorter_horizons}")
        if not 0.5 < self.goal_confidence <= 1.0:
            raise ValueError(f"goal_confidence must be in (0.5, 1], got {self.goal_confidence}")
        if self.move_cost < 0:
            raise ValueError(f"move_cost must be >= 0, got {self.move_cost}")
        if not RANDOM_PUSH[0] < self.max_push <= EDGE_PUSH_MAX:
            raise ValueError(f"max_push must be in ({RANDOM_PUSH[0]}, {EDGE_PUSH_MAX}] m (the pushes the data holds), "
                             f"got {self.max_push}")
        if not WORKSPACE[0] <= self.dump_x_min < WORKSPACE[1]:
            raise ValueError(f"dump_x_min must be in [{WORKSPACE[0]}, {WORKSPACE[1]}) m (the placement bounds), "
                             f"got {self.dump_x_min}")
        if self.table_xy is not None and not (len(self.table_xy) == 4 and self.table_xy[0] < self.table_xy[1]
                                                and self.table_xy[2] < self.table_xy[3]):
            raise ValueError(f"table_xy must be (x_min, x_max, y_min, y_max) with min < max, got {self.table_xy}")
        if self.edge_margin < 0:
            raise ValueError(f"edge_margin must be >= 0, got {self.edge_margin}")
        if self.reach_penalty < 0 or self.reach_margin < 0:
            raise ValueError(f"reach_penalty and reach_margin must be >= 0, got {self.reach_penalty}, "
                             f"{self.reach_margin}")


def move_cost(plans: Plans) -> np.ndarray:
    """How far each plan's placements lie from the middle of the placement bounds, summed over steps: (N,)."""
    lo, hi = PARAM_LOW[plans.skill], PARAM_HIGH[plans.skill]  # (N, H, P)
    unit = (plans.params - lo) / (hi - lo)  # (N, H, P) in [0, 1]
    place = ((2 * unit - 1) ** 2).mean(-1)
    return np.where(plans.skill == Skill.PUSH, 0.0, place).sum(1)


def outside_reach(xy: torch.Tensor, margin: float) -> torch.Tensor:
    """How far (m) each point (..., 2) lies outside the workspace grown by ``margin``; 0 inside it."""
    lo = torch.tensor([WORKSPACE[0], WORKSPACE[2]]) - margin
    hi = torch.tensor([WORKSPACE[1], WORKSPACE[3]]) + margin
    return torch.linalg.vector_norm((lo - xy).clamp(min=0) + (xy - hi).clamp(min=0), dim=-1)


def inside_edge(xy: torch.Tensor, table_xy: tuple[float, float, float, float]) -> torch.Tensor:
    """How far (m) each point (..., 2) lies inside the nearest edge of the table top ``table_xy``; negative past
    it."""
    x0, x1, y0, y1 = table_xy
    x, y = xy[..., 0], xy[..., 1]
    return torch.minimum(torch.minimum(x - x0, x1 - x), torch.minimum(y - y0, y1 - y))


def fewest_steps(unmet: list, movable: set[int]) -> int:
    """A lower bound on the steps a plan needs for the ``unmet`` literals (``goals.Literal``): each literal between
    a movable object and one that is not (the table, the shelf) needs that object moved, one object per step, so
    ``boundary(*, table)`` over three objects needs three. At least 1. Plans start at this horizon rather than at
    1, which would only spend CEM runs on horizons that cannot hold the goal (one push that carries another object
    along, or one dump that empties two objects, can do more: then the plan is a step longer than needed)."""
    must_move = {lit.a if lit.a in movable else lit.b for lit in unmet if (lit.a in movable) != (lit.b in movable)}
    return max(1, len(must_move))


@dataclass
class PlanStep:
    skill: str
    track_id: int
    params: np.ndarray  # (2,) as the simulator takes them

    def __str__(self) -> str:
        if self.skill == "push":
            return f"push(#{self.track_id}, direction={self.params[0]:.2f} rad, length={self.params[1]:.3f} m)"
        return f"{self.skill}(#{self.track_id}, x={self.params[0]:.3f}, y={self.params[1]:.3f})"


@dataclass
class PlanResult:
    steps: list[PlanStep]
    cost: float
    goal_probability: np.ndarray  # (M,) predicted probability that each literal holds after the plan
    seconds: float
    evaluated: int

    @property
    def predicted_success(self) -> bool:
        return bool((self.goal_probability > 0.5).all())


class RelationalPlanner:
    """CEM over skills x objects x parameters with the model's latent rollouts as the cost."""

    def __init__(self, model: RelationalDynamics, cfg: PlannerConfig = PlannerConfig(),
                 push_reach: PushReach | None = None) -> None:
        self.model, self.cfg, self.push_reach = model.eval(), cfg, push_reach

    @torch.no_grad()
    def plan(self, memory: ObjectMemory, goal: Goal, movable: list[int], containers: set[int] = frozenset(),
             exclude: set[tuple[str, int]] = frozenset(), outside: set[int] = frozenset()) -> PlanResult:
        """Plan for ``goal`` (literals over tracker IDs) acting on the ``movable`` tracker IDs.

        ``containers`` are the objects pick-and-dump may act on; ``exclude`` holds (skill, tracker ID) pairs
        not to use at any step (the closed loop puts there what the arm just failed to execute). ``outside``
        holds tracker IDs the caller sees outside every other object right now: the inside heuristic does not
        refuse them at step 0 whatever D_r predicts (not in the paper; see ``agent.seen_outside``).
        """
        if memory.carry is None:
            raise ValueError("the memory holds no observation yet: observe before planning")
        in_state = set(memory.in_state())
        missing = sorted(goal.objects() - in_state)
        if missing:
            raise GoalObjectLost(f"goal objects {missing} are not in the model's state (known: {sorted(in_state)})")
        acting = [t for t in movable if t in in_state]
        if not acting:
            raise NothingToActOn("no movable object in the state to act on")
        carry = memory.carry
        m = self.model
        # Plan over the slots in the state only (the memory has room for n_ids): (1, K, W).
        keep = torch.nonzero(carry.present[0]).squeeze(1)
        compact = {int(s): k for k, s in enumerate(keep)}
        state, ids0 = carry.state[:, keep], keep.unsqueeze(0)
        k_all = len(keep)
        slots = torch.tensor([compact[memory.slot_of(t)] for t in acting])
        # Heuristic (paper): never act directly on an object predicted to be inside another.
        contained = (inside_probability(m.relation_decoder, state, slots.unsqueeze(0))[0] > 0.5).numpy()
        contained &= ~np.array([t in outside for t in acting])
        allowed = np.zeros((len(Skill), len(acting)), dtype=bool)
        allowed[Skill.PUSH] = allowed[Skill.PICK_AND_PLACE] = ~contained
        allowed[Skill.PICK_AND_DUMP] = [t in containers for t in acting]
        allowed[Skill.PICK_AND_DUMP] &= ~contained
        if not allowed.any():
            raise NothingToActOn("every movable object is predicted inside another: nothing may be acted on")
        for skill, t in exclude:
            if t in acting:
                allowed[Skill.from_label(skill), acting.index(t)] = False
        if not allowed.any():
            raise NothingToActOn(f"every allowed (skill, object) pair is excluded ({sorted(exclude)})")
        # An object the goal wants on the table's boundary may go past the reach box: the boundary band (10 cm
        # from the table's edge) lies mostly outside it.
        to_edge = {lit.a for lit in goal.literals if lit.relation == "boundary" and lit.value}
        reach_exempt = torch.tensor([t in to_edge for t in acting])
        lit_a = torch.tensor([compact[memory.slot_of(lit.a)] for lit in goal.literals])
        lit_b = torch.tensor([compact[memory.slot_of(lit.b)] for lit in goal.literals])
        lit_r = torch.tensor([lit.relation_index for lit in goal.literals])
        lit_v = torch.tensor([float(lit.value) for lit in goal.literals])

        def literal_logits(x: torch.Tensor) -> torch.Tensor:
            """x: (N, K, W) latents -> (N, M) the goal literals' logits."""
            return m.relation_decoder.pairs(x, lit_a, lit_b)[:, torch.arange(len(lit_r)), lit_r]

        floor = -float(np.log(self.cfg.goal_confidence))  # cross entropy of a literal held at that confidence

        def goal_cost(logits: torch.Tensor) -> torch.Tensor:
            """(N, M) logits -> (N,) the literals' cross entropy past the confidence floor, summed."""
            bce = torch.nn.functional.binary_cross_entropy_with_logits(
                logits, lit_v.expand_as(logits), reduction="none")
            return (bce - floor).clamp(min=0).sum(1)

        def rollout(plans: Plans) -> tuple[torch.Tensor, torch.Tensor]:
            """(N, M) the literals' logits after each plan, (N,) its penalties."""
            n = len(plans)
            x = state.expand(n, -1, -1)
            present = torch.ones(n, k_all, dtype=torch.bool)
            ids = ids0.expand(n, -1)
            penalty = torch.zeros(n)
            rows = torch.arange(n)
            for h in range(plans.skill.shape[1]):
                skill, obj = torch.from_numpy(plans.skill[:, h]), torch.from_numpy(plans.obj[:, h])
                actor = slots[obj]
                if h:
                    inside = inside_probability(m.relation_decoder, x, actor.unsqueeze(1))[:, 0]
                    penalty += self.cfg.inside_penalty * (inside > 0.5).float()
                params = plans.params[:, h]  # (N, 2)
                theta = theta_batch(skill, torch.from_numpy(params).float())
                centre = m.pose_decoder(x[rows, actor])[:, :2]  # (N, 2) the actor's predicted centre
                before = outside_reach(centre, self.cfg.reach_margin)
                if self.push_reach is not None:
                    beyond = torch.from_numpy(self.push_reach(centre.numpy().astype(np.float64), params[:, 0],
                                                              params[:, 1]))
                    penalty += self.cfg.reach_penalty * ((beyond > 0) & (skill == Skill.PUSH)).float()
                x = m.step(x, present, ids, skill, actor, theta)
                moved = m.pose_decoder(x[rows, actor])[:, :2]
                after = outside_reach(moved, self.cfg.reach_margin)
                farther = (after > before + 0.01) & ~reach_exempt[obj]
                penalty += self.cfg.reach_penalty * farther.float()
                if self.cfg.table_xy is not None:
                    edge = inside_edge(moved, self.cfg.table_xy)
                    toward = (edge < self.cfg.edge_margin) & (edge < inside_edge(centre, self.cfg.table_xy))
                    penalty += self.cfg.reach_penalty * toward.float()
            return literal_logits(x), penalty

        def cost_fn(plans: Plans) -> np.ndarray:
            logits, penalty = rollout(plans)
            return (goal_cost(logits) + penalty).numpy() + self.cfg.move_cost * move_cost(plans)

        t0 = time.perf_counter()
        now = torch.sigmoid(literal_logits(state)[0])
        unmet_mask = ((now > 0.5).float() != lit_v).numpy()
        unmet = int(unmet_mask.sum())
        longest = min(self.cfg.horizon_limit, max(self.cfg.max_horizon, unmet) + self.cfg.horizon_slack)
        shortest = min(longest, fewest_steps([lit for lit, u in zip(goal.literals, unmet_mask, strict=True) if u],
                                             set(movable)))
        shortest = max(1, shortest - self.cfg.shorter_horizons)
        evaluated, best = 0, None
        for horizon in range(shortest, longest + 1):
            ccfg = replace(self.cfg.cem, horizon=horizon, seed=self.cfg.cem.seed + horizon)
            res = cem(cost_fn, allowed, *param_bounds(self.cfg.max_push, self.cfg.dump_x_min), ccfg)
            evaluated += res.evaluated
            prob = torch.sigmoid(rollout(res.best)[0][0])
            prob = torch.where(lit_v > 0, prob, 1 - prob).numpy()
            # The first horizon whose plan is predicted to hold the goal, even where a shorter plan that does not
            # costs less (a longer plan pays more move cost and penalties); failing that, the cheapest plan.
            if (prob > 0.5).all():
                best = (res, prob)
                break
            if best is None or res.best_cost < best[0].best_cost:
                best = (res, prob)
        res, prob = best
        steps = [PlanStep(Skill(int(res.best.skill[0, h])).label, acting[int(res.best.obj[0, h])],
                          res.best.params[0, h].copy()) for h in range(res.best.skill.shape[1])]
        return PlanResult(steps, res.best_cost, prob, time.perf_counter() - t0, evaluated)
