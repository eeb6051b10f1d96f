"""The epsilon-greedy pushing policy (paper section IV-A) and the record of a plan.

One policy step: with probability ``greedy_probability`` sample a greedy push (steered:
executed up to the cost minimum along its path, at most d_g) or else a random push (run
its full d_r), object-centric (:class:`PushSampler`), and roll it out on the engine.
A greedy push that does not lower the cost is a zero-length push: nothing is executed.
With ``greedy_candidates`` K > 1 a greedy step samples K pushes, rolls them out as one
batch and executes the one that lowers the cost most (K = 1 is the paper's policy).
A random push that would carry a block out of the workspace is invalid and dropped.
With ``clear_probability`` p > 0 (problems with blocks that have no goal), a greedy step is,
with probability p, spent instead on a free block in the way of a block not at goal: pushed
out of that block's path over d_r and kept if the cost does not rise.
With ``greedy_min_gain`` g > 0 a greedy push is kept only if it lowers the cost by at least g
(cost units: weighted length) or brings one more block within tolerance: pushes that gain a
hair are not executed (0: any decrease, the paper's policy).
With ``disturb_penalty`` c > 0 a greedy push pays c (cost units) for every block at goal, other
than the one it targets, that it moves by more than :data:`DISTURB_FRACTION` of that block's goal
tolerance: it is executed only if it lowers the cost by more than it pays, and of several
candidates the one with the lowest cost plus penalty is taken. In the surrogate a placed block
nudged within its tolerance is free; in a real plant the pushes that nudge placed blocks lose
more of them than they place (``benchmarks/closed_loop.md``). 0: no penalty, the paper's policy.
With :attr:`EpsilonGreedyPolicy.head_transit` set (a closed loop's plans), a greedy push at a
plan's head is, of several sampled that lower the cost, the cheapest for the robot to reach
from its last push (:mod:`.transit`); with its ``disturb_margin`` set, of those that disturb the
fewest placed blocks counting the ones the push would disturb with its line shifted sideways by the
margin (:meth:`EpsilonGreedyPolicy.disturbed_with_margin`).
With ``random_candidates`` K > 1 a random step samples K random pushes, rolls them out as one
batch and executes the valid one that disturbs the fewest blocks at goal in that sense (the first
sampled of those tied), so that a random push does not scatter placed blocks a real plant then
loses; it also makes ILS worse at leaving local minima (``benchmarks/closed_loop.md``; K = 1:
the paper's policy).
:meth:`EpsilonGreedyPolicy.extraction` (ILS kicks, not in the paper) pushes a block not at goal out
of where it sits, in the direction that disturbs the rest least.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..surrogate.base import PushEngine
from .actions import Push, PushSampler
from .transit import HeadTransit


@dataclass(frozen=True)
class PlanStep:
    """An executed push and the state the surrogate predicts after it."""

    push: Push
    distance: float  # pusher travel actually executed (length units)
    state: np.ndarray | None  # predicted state after the push, (n, 3); None once dropped (keep_states=False)
    cost: float  # cost to goal of ``state``

    def to_json(self) -> dict:
        p = self.push
        return {"start": [float(v) for v in p.start], "direction": [float(v) for v in p.direction],
                "distance": float(self.distance), "max_distance": float(p.max_distance),
                "greedy": bool(p.greedy), "block": int(p.block), "cost": float(self.cost)}


EXTRACT_SIDES = 2.0
"""How far an extraction push (:meth:`EpsilonGreedyPolicy.extraction`) takes its block: this many
times the block's longer side (two sides took a turned block out of its letter's column on
word-abc8; ``benchmarks/generality.md``)."""


DISTURB_FRACTION = 1.0 / 3.0
"""A greedy push disturbs a block at goal (``disturb_penalty``) when it moves it by more than this
fraction of the block's goal tolerance (1 mm for Word-IcRa's 3 mm)."""


def disturbance_distances(goal_arrays) -> np.ndarray:
    """(n,) how far each block at goal may be moved before a greedy push counts as disturbing it
    (``disturb_penalty``): :data:`DISTURB_FRACTION` of its goal's tolerance; inf for blocks
    without a goal."""
    group = goal_arrays.block_group
    return np.where(group >= 0, DISTURB_FRACTION * goal_arrays.tolerance[np.maximum(group, 0)], np.inf)


def disturbed_blocks(state: np.ndarray, at_goal: np.ndarray, new_states: np.ndarray, targets,
                     move: np.ndarray) -> np.ndarray:
    """(B,) the blocks at goal in ``state`` (``at_goal``), other than each push's target, that each of
    ``new_states`` (B, n, 3) has moved by more than ``move`` (:func:`disturbance_distances`)."""
    moved = np.hypot(new_states[:, :, 0] - state[:, 0], new_states[:, :, 1] - state[:, 1]) > move
    moved &= at_goal
    moved[np.arange(len(new_states)), np.asarray(targets, dtype=np.int64)] = False
    return moved.sum(axis=1)


def random_action_probability(i: int, rho0: float) -> float:
    """ILS annealing (Algorithm 2, lines 5-6): rho = rho0 / i, eps = 1 / (1 + exp(1 / rho)),
    the chance of a *random* action at local-search step i (1-based)."""
    x = i / rho0
    return 0.0 if x > 700 else 1.0 / (1.0 + math.exp(x))


class EpsilonGreedyPolicy:
    """Samples and rolls out one push at a time."""

    def __init__(self, engine: PushEngine, sampler: PushSampler, *, greedy_distance: float,
                 random_distance: float, greedy_candidates: int = 1, clear_probability: float = 0.0,
                 greedy_min_gain: float = 0.0, disturb_penalty: float = 0.0, random_candidates: int = 1):
        if int(greedy_candidates) < 1:
            raise ValueError(f"greedy_candidates must be >= 1, got {greedy_candidates!r}")
        if int(random_candidates) < 1:
            raise ValueError(f"random_candidates must be >= 1, got {random_candidates!r}")
        self.random_candidates = int(random_candidates)
        self.engine = engine
        self.goals = engine.goals
        self.sampler = sampler
        self.greedy_distance = greedy_distance
        self.random_distance = random_distance
        self.greedy_candidates = int(greedy_candidates)
        if not 0.0 <= float(clear_probability) <= 1.0:
            raise ValueError(f"clear_probability must be in [0, 1], got {clear_probability!r}")
        # only problems with free blocks draw for clearing pushes (the others keep their random stream)
        self.clear_probability = float(clear_probability) if sampler.free.any() else 0.0
        if not (math.isfinite(float(greedy_min_gain)) and float(greedy_min_gain) >= 0.0):
            raise ValueError(f"greedy_min_gain must be a number >= 0, got {greedy_min_gain!r}")
        self.greedy_min_gain = float(greedy_min_gain)
        if not (math.isfinite(float(disturb_penalty)) and float(disturb_penalty) >= 0.0):
            raise ValueError(f"disturb_penalty must be a number >= 0, got {disturb_penalty!r}")
        self.disturb_penalty = float(disturb_penalty)
        self._disturb_move = disturbance_distances(self.goals.arrays)
        self.samples = 0  # policy steps taken
        self.failed_samples = 0  # no pre-push pose found
        self.reject = None  # optional (state, Push) -> bool: pushes never to execute (e.g. aborted by a robot)
        self.head_transit: HeadTransit | None = None  # how a plan's first greedy push is chosen (None: as any)

    def step(self, state: np.ndarray, cost: float, greedy_probability: float,
             rng: np.random.Generator, *, random_candidates: int | None = None,
             head: bool = False) -> PlanStep | None:
        """One policy step from ``state``: the executed push, or None if nothing was executed.
        ``random_candidates``: random pushes sampled if the step is random, instead of
        :attr:`random_candidates` (None: that; a search's plan head uses it). ``head``: the
        step would be the plan's first push; with :attr:`head_transit` set, a greedy one is the
        improving push of several sampled that is cheapest to reach (:meth:`nearest_greedy`)."""
        self.samples += 1
        k_random = self.random_candidates if random_candidates is None else int(random_candidates)
        greedy = bool(rng.random() < greedy_probability)
        at_goal, target = self.goals.status(state)
        # a clearing step: a free block in the way pushed out of the path, in full, kept if the cost does not rise
        clearing = greedy and self.clear_probability > 0.0 and rng.random() < self.clear_probability
        if greedy and not clearing and head and self.head_transit is not None:
            return self.nearest_greedy(state, cost, rng, self.head_transit, at_goal=at_goal, target=target)
        if clearing:
            push = self.sampler.sample_clearing(state, at_goal, target, rng, distance=self.random_distance)
        elif greedy and self.greedy_candidates > 1:
            return self._best_greedy(state, cost, at_goal, target, rng)
        elif not greedy and k_random > 1:
            return self._gentlest_random(state, at_goal, target, rng, count=k_random)
        else:
            push = self.sampler.sample(state, at_goal, target, rng, greedy=greedy,
                                       greedy_distance=self.greedy_distance, random_distance=self.random_distance)
        if push is None:
            self.failed_samples += 1
            return None
        if self.reject is not None and self.reject(state, push):
            return None
        steered = greedy and not clearing
        r = self.engine.push(state, push.start, push.direction, push.max_distance, greedy=steered)
        if not r.valid or r.distance <= 0.0:
            return None
        if steered and not r.cost < cost - 1e-12:
            return None
        if steered and self.disturb_penalty > 0.0 and not (
                r.cost + self._penalty(state, at_goal, r.state[None], [push.block])[0] < cost - 1e-12):
            return None
        if steered and self.greedy_min_gain > 0.0 and not self._worth(state, cost, r.cost, r.state):
            return None
        if clearing and r.cost > cost + 1e-12:
            return None
        return PlanStep(push, r.distance, r.state, r.cost)

    def _worth(self, state: np.ndarray, cost: float, new_cost: float, new_state: np.ndarray) -> bool:
        """Whether lowering the cost from ``cost`` to ``new_cost`` (reached at ``new_state``) is
        worth a push: by ``greedy_min_gain`` at least, or with one more block at goal."""
        return (new_cost <= cost - self.greedy_min_gain
                or self.goals.num_at_goal(new_state) > self.goals.num_at_goal(state))

    def candidates(self, state, at_goal, target, rng, *, greedy: bool, count: int) -> list[Push]:
        """``count`` pushes sampled from ``state`` (greedy or random), less those with no pre-push
        pose and those :attr:`reject` refuses."""
        pushes = []
        for _ in range(count):
            push = self.sampler.sample(state, at_goal, target, rng, greedy=greedy,
                                       greedy_distance=self.greedy_distance, random_distance=self.random_distance)
            if push is None:
                self.failed_samples += 1
            elif self.reject is None or not self.reject(state, push):
                pushes.append(push)
        return pushes

    def _best_greedy(self, state, cost, at_goal, target, rng) -> PlanStep | None:
        """The greedy push, of ``greedy_candidates`` sampled, that lowers the cost most."""
        pushes = self.candidates(state, at_goal, target, rng, greedy=True, count=self.greedy_candidates)
        if not pushes:
            return None
        step = self._lowest(state, pushes, greedy=True, below=cost - 1e-12, at_goal=at_goal)
        if step is not None and self.greedy_min_gain > 0.0 and not self._worth(state, cost, step.cost, step.state):
            return None
        return step

    def nearest_greedy(self, state: np.ndarray, cost: float, rng: np.random.Generator, head: HeadTransit, *,
                       at_goal: np.ndarray | None = None, target: np.ndarray | None = None) -> PlanStep | None:
        """Of ``head.candidates`` greedy pushes sampled from ``state`` (of cost ``cost``), the one
        cheapest to reach from ``head.previous`` (:meth:`HeadTransit.cost`; the first sampled of
        those tied) among those that lower the cost as a greedy push must (below ``cost``, with
        the penalty and the least gain the policy sets); None if none does. With
        ``head.disturb_margin`` set, of those that disturb the fewest placed blocks with that
        margin (:meth:`disturbed_with_margin`)."""
        if at_goal is None or target is None:
            at_goal, target = self.goals.status(state)
        pushes = self.candidates(state, at_goal, target, rng, greedy=True, count=head.candidates)
        if not pushes:
            return None
        b, _, ok = self._scored(state, pushes, greedy=True, below=cost - 1e-12, at_goal=at_goal)
        if self.greedy_min_gain > 0.0:
            ok &= np.array([bool(k) and self._worth(state, cost, float(b.cost[j]), b.states[j])
                            for j, k in enumerate(ok)])
        if not ok.any():
            return None
        idx = np.flatnonzero(ok)
        transit = np.array([head.cost(pushes[i]) for i in idx])
        if head.disturb_margin is None:
            j = int(idx[np.argmin(transit)])
        else:  # fewest placed blocks disturbed, with the margin, first; then the cheapest to reach
            disturbed = self.disturbed_with_margin(state, at_goal, b.states[idx], [pushes[i] for i in idx],
                                                   b.distance[idx], margin=head.disturb_margin)
            j = int(idx[np.lexsort((transit, disturbed))[0]])
        return PlanStep(pushes[j], float(b.distance[j]), np.array(b.states[j]), float(b.cost[j]))

    def _gentlest_random(self, state, at_goal, target, rng, *, count: int) -> PlanStep | None:
        """The random push, of ``count`` sampled, that moves the fewest blocks at goal other
        than its target past their disturbance distance (the first sampled of those tied)."""
        pushes = self.candidates(state, at_goal, target, rng, greedy=False, count=count)
        if not pushes:
            return None
        b = self.rollouts(state, pushes, greedy=False)
        ok = b.valid & (b.distance > 0.0)
        if not ok.any():
            return None
        disturbed = self._disturbed(state, at_goal, b.states, [p.block for p in pushes])
        j = int(np.flatnonzero(ok)[np.argmin(disturbed[ok])])  # argmin: the first of those tied
        return PlanStep(pushes[j], float(b.distance[j]), np.array(b.states[j]), float(b.cost[j]))

    def extraction(self, state: np.ndarray, rng: np.random.Generator) -> PlanStep | None:
        """An extraction push from ``state`` (one policy step): a block not at goal, picked at
        random, pushed out over :data:`EXTRACT_SIDES` of its sides, the pusher's face centred on
        it (:meth:`~rearrange_drake.core.planning.actions.PushSampler.sample_extractions`), in
        the direction of the velocity set that leaves the lowest cost, i.e. that disturbs its
        neighbours least (rolled out as one batch). A flat face turns a turned block flush as it
        pushes it, and out of its neighbours' way a search can bring it back aligned: no straight
        push turns a block back between placed neighbours, or takes one out through a letter
        closed around it. None if no such push is executable."""
        self.samples += 1
        at_goal, _ = self.goals.status(state)
        pushes = self.sampler.sample_extractions(state, at_goal, rng, sides=EXTRACT_SIDES)
        if self.reject is not None:
            pushes = [p for p in pushes if not self.reject(state, p)]
        if not pushes:
            self.failed_samples += 1
            return None
        return self._lowest(state, pushes, greedy=False)

    def _disturbed(self, state: np.ndarray, at_goal: np.ndarray, new_states: np.ndarray, targets) -> np.ndarray:
        """(B,) the blocks at goal in ``state``, other than each push's target, that each of
        ``new_states`` (B, n, 3) has moved past their disturbance distance."""
        return disturbed_blocks(state, at_goal, new_states, targets, self._disturb_move)

    def disturbed_with_margin(self, state: np.ndarray, at_goal: np.ndarray, new_states: np.ndarray,
                              pushes: list[Push], distances: np.ndarray, *, margin: float) -> np.ndarray:
        """(B,) the most blocks at goal in ``state`` (other than each push's target) that each of
        ``pushes``, executed over ``distances`` to ``new_states`` (B, n, 3), moves past their
        disturbance distance, or would move with its start shifted by ``margin`` (length units)
        to either side across its direction (rolled out again over the same distance, not
        steered; a shifted start on a block moves nothing). Margin 0: :meth:`_disturbed`."""
        targets = [p.block for p in pushes]
        count = self._disturbed(state, at_goal, new_states, targets)
        m = float(margin)
        if m <= 0.0 or not len(pushes) or not at_goal.any():
            return count
        starts = np.array([p.start[:2] for p in pushes], dtype=np.float64)
        dirs = np.array([p.direction for p in pushes], dtype=np.float64)
        side = np.stack([-dirs[:, 1], dirs[:, 0]], axis=1)
        dist = np.asarray(distances, dtype=np.float64)
        b = self.engine.push_batch(state, np.concatenate([starts + m * side, starts - m * side]),
                                   np.concatenate([dirs, dirs]), np.concatenate([dist, dist]),
                                   np.zeros(2 * len(pushes), dtype=bool))
        shifted = self._disturbed(state, at_goal, b.states, targets + targets)
        return np.maximum(count, np.maximum(shifted[:len(pushes)], shifted[len(pushes):]))

    def _penalty(self, state: np.ndarray, at_goal: np.ndarray, new_states: np.ndarray, targets) -> np.ndarray:
        """(B,) ``disturb_penalty`` times :meth:`_disturbed`."""
        return self.disturb_penalty * self._disturbed(state, at_goal, new_states, targets)

    def rollouts(self, state: np.ndarray, pushes: list[Push], *, greedy: bool):
        """``pushes`` rolled out from ``state`` as one batch (steered if ``greedy``)."""
        return self.engine.push_batch(state, np.array([p.start[:2] for p in pushes]),
                                      np.array([p.direction for p in pushes]),
                                      np.array([p.max_distance for p in pushes]), np.full(len(pushes), greedy))

    def _scored(self, state: np.ndarray, pushes: list[Push], *, greedy: bool, below: float | None,
                at_goal: np.ndarray | None):
        """``pushes`` rolled out from ``state`` as one batch (steered if ``greedy``): (the batch,
        each push's score: its cost, plus :meth:`_penalty` given ``at_goal`` and a
        ``disturb_penalty``, and which are valid, move the pusher and score under ``below``)."""
        b = self.rollouts(state, pushes, greedy=greedy)
        score = b.cost
        if at_goal is not None and self.disturb_penalty > 0.0:
            score = b.cost + self._penalty(state, at_goal, b.states, [p.block for p in pushes])
        ok = b.valid & (b.distance > 0.0)
        if below is not None:
            ok &= score < below
        return b, score, ok

    def _lowest(self, state: np.ndarray, pushes: list[Push], *, greedy: bool,
                below: float | None = None, at_goal: np.ndarray | None = None) -> PlanStep | None:
        """Of ``pushes``, rolled out from ``state`` as one batch (steered if ``greedy``), the valid
        one that moves the pusher and leaves the lowest cost (under ``below`` if given), or None.
        Given ``at_goal`` (and a ``disturb_penalty``), the cost plus :meth:`_penalty` is compared."""
        b, score, ok = self._scored(state, pushes, greedy=greedy, below=below, at_goal=at_goal)
        if not ok.any():
            return None
        j = int(np.flatnonzero(ok)[np.argmin(score[ok])])
        return PlanStep(pushes[j], float(b.distance[j]), np.array(b.states[j]), float(b.cost[j]))
