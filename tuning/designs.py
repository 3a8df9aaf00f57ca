"""Study designs of the two seeds, as trial tables (NumPy, reproducible from a seed).

Avateering (seed 1, §V-C): every user tries each of the five techniques (FREE = free avateering,
the control, plus the four agent techniques) ``tries`` times. "The order of techniques executed at
each trial are randomized but ensured to be unique": the session of a user is ``tries`` rounds,
each round a random permutation of the techniques, and no two rounds of a user share the same
permutation (5! = 120 orders). With more tries than orders (few techniques, or a large-N study)
every order is used equally often (± 1) instead. The seed's size is 15 users × 5 tries × 5
techniques = 375 trials.

Handover (seed 2, §IV-A.2): per partner and posture (engine bay, hydraulic lift, lying under car),
5 *base* handovers first (medium speed ≈ ½ human speed, visual trigger), then in random order each
of the 5 speeds 3 times (visual trigger) and the verbal trigger 5 times (at the medium speed):
25 trials per posture, 75 per partner, 7 partners = 525 trials per direction (Table I). Speeds are
geometric from 1× to ¼× the human reaching speed, so the medium one (Sp. 3) is exactly ½×.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np

from jaxtele.errors import RangeError

TECHNIQUE_NAMES = ("FREE", "NO_DOF", "NO_DOF_JIT", "ONE_DOF", "TWO_DOF")
POSTURES = ("engine_bay", "hydraulic_lift", "lying_under_car")
SPEED_FACTORS = (1.0, 2.0 ** -0.5, 0.5, 2.0 ** -1.5, 0.25)  # Sp. 1 (= human speed) .. Sp. 5
SPEED_NAMES = ("Sp. 1", "Sp. 2", "Sp. 3", "Sp. 4", "Sp. 5")
BASE_SPEED = 2  # index of the medium speed (≈ ½ human speed), used by base and verbal trials
TRIGGERS = ("visual", "verbal")
KINDS = ("base", "speed", "verbal")


class AvateeringDesign(NamedTuple):
    """One row per trial, in session order within each user. All arrays shape=(N,), int32."""

    user: np.ndarray        # 0 .. n_users-1
    technique: np.ndarray   # index into ``techniques``
    attempt: np.ndarray     # 0 .. tries-1 (which round of the user's session)
    position: np.ndarray    # 0 .. tries*k-1 (order in the user's session)
    techniques: tuple       # technique names, static

    @property
    def n(self) -> int:
        return int(self.user.size)


def avateering_design(n_users: int = 15, tries: int = 5, *, seed: int = 0,
                      techniques: tuple = TECHNIQUE_NAMES) -> AvateeringDesign:
    """Trial table of the avateering study: randomised, unique technique orders per user.

    >>> d = avateering_design(15, 5, seed=0)
    >>> d.n
    375
    """
    k = len(techniques)
    if n_users < 1:
        raise RangeError(f"n_users: must be >= 1, got {n_users}")
    if tries < 1:
        raise RangeError(f"tries: must be >= 1, got {tries}")
    n_perm = 1
    for i in range(2, k + 1):
        n_perm *= i
    rng = np.random.default_rng(seed)
    users, techs, attempts, pos = [], [], [], []
    for u in range(n_users):
        if tries > n_perm:  # more rounds than orders: every order equally often, then random
            allp = list(itertools.permutations(range(k)))
            reps = [allp[i] for i in rng.permutation(len(allp))] * (tries // n_perm)
            extra = rng.choice(len(allp), size=tries - len(reps), replace=False)
            orders = reps + [allp[i] for i in extra]
            orders = [orders[i] for i in rng.permutation(len(orders))]
        elif tries * 4 <= n_perm:  # rejection sampling is cheap
            seen: set = set()
            orders = []
            while len(orders) < tries:
                o = tuple(int(v) for v in rng.permutation(k))
                if o not in seen:
                    seen.add(o)
                    orders.append(o)
        else:
            allp = list(itertools.permutations(range(k)))
            pick = rng.choice(len(allp), size=tries, replace=False)
            orders = [allp[i] for i in pick]
        for a, o in enumerate(orders):
            for j, t in enumerate(o):
                users.append(u)
                techs.append(t)
                attempts.append(a)
                pos.append(a * k + j)
    i32 = lambda v: np.asarray(v, dtype=np.int32)
    return AvateeringDesign(i32(users), i32(techs), i32(attempts), i32(pos), tuple(techniques))


class HandoverDesign(NamedTuple):
    """One row per trial, in session order within each (partner, posture). Arrays shape=(N,)."""

    partner: np.ndarray     # int32, 0 .. n_partners-1
    posture: np.ndarray     # int32, index into POSTURES
    speed: np.ndarray       # int32, index into SPEED_FACTORS (0 = fastest)
    verbal: np.ndarray      # bool, verbal trigger (else visual)
    kind: np.ndarray        # int32, index into KINDS: base / speed / verbal
    position: np.ndarray    # int32, order within the (partner, posture) session

    @property
    def n(self) -> int:
        return int(self.partner.size)

    @property
    def speed_factor(self) -> np.ndarray:
        return np.asarray(SPEED_FACTORS, dtype=np.float32)[self.speed]


def handover_design(n_partners: int = 7, *, seed: int = 0, n_base: int = 5, speed_reps: int = 3,
                    verbal_reps: int = 5, postures: tuple = POSTURES) -> HandoverDesign:
    """Trial table of the handover study (seed 2): base trials first, the rest in random order.

    >>> handover_design(7, seed=0).n
    525
    """
    if n_partners < 1:
        raise RangeError(f"n_partners: must be >= 1, got {n_partners}")
    for name, v in (("n_base", n_base), ("speed_reps", speed_reps), ("verbal_reps", verbal_reps)):
        if v < 0:
            raise RangeError(f"{name}: must be >= 0, got {v}")
    rng = np.random.default_rng(seed)
    rows = []
    for pa in range(n_partners):
        for po_name in postures:
            po = POSTURES.index(po_name)
            block = [(s, False, 1) for s in range(len(SPEED_FACTORS)) for _ in range(speed_reps)]
            block += [(BASE_SPEED, True, 2)] * verbal_reps
            order = rng.permutation(len(block))
            session = [(BASE_SPEED, False, 0)] * n_base + [block[i] for i in order]
            for j, (s, vb, kd) in enumerate(session):
                rows.append((pa, po, s, vb, kd, j))
    a = np.asarray(rows, dtype=np.int64).reshape(-1, 6)
    return HandoverDesign(a[:, 0].astype(np.int32), a[:, 1].astype(np.int32),
                          a[:, 2].astype(np.int32), a[:, 3].astype(bool),
                          a[:, 4].astype(np.int32), a[:, 5].astype(np.int32))


__all__ = [
    "AvateeringDesign", "BASE_SPEED", "HandoverDesign", "KINDS", "POSTURES", "SPEED_FACTORS",
    "SPEED_NAMES", "TECHNIQUE_NAMES", "TRIGGERS", "avateering_design", "handover_design",
]
