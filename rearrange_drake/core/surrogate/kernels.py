"""Compiled kernels of the planar quasi-static push surrogate.

Model (position based, quasi-static): the pusher, a rectangle that does not rotate,
advances in small steps along a unit direction v. After each step, penetrations are
projected out, Gauss-Seidel fashion, over a few iterations:

- a contact moves exactly one block, along the contact normal: the pusher always
  moves the block; between two blocks, the one ahead along v is moved (the one the
  normal points into if n.v >= 0, else the other). So a push propagates through
  chains of blocks several deep and no block is ever driven against the push;
- a line contact whose segment spans the block's centre is solved as two points
  (the block translates and turns just enough to lie flush: flat pushes stay
  straight); otherwise the correction acts at one contact point with the block's
  quasi-static translation/rotation
  mobility: rotation is weighted by 1/rho^2, rho the radius of the block's
  ellipsoidal limit surface (0.383 side for a square with uniform support pressure),
  so off-centre pushes turn blocks and two-point fence contact aligns them;
- Coulomb friction at contacts (pusher/block and block/block) as a position-level
  tangential correction bounded by mu times the normal correction;
- blocks move only while pushed (no velocity state), and after each step a block's
  displacement component against v is removed, so x_dot . v >= 0 holds exactly.

Stretches of the push in which nothing moves are skipped analytically (the pusher
jumps to the next possible contact). The cost to goal is tracked along the push by
re-evaluating only the goal groups whose blocks moved.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..goals import group_cost, tracker_init, tracker_update
from .base import RolloutStatus

# the push statuses as plain ints, which numba compiles in as constants
STATUS_OK = int(RolloutStatus.OK)
STATUS_START_IN_COLLISION = int(RolloutStatus.START_IN_COLLISION)
STATUS_BLOCK_OUT_OF_BOUNDS = int(RolloutStatus.BLOCK_OUT_OF_BOUNDS)
STATUS_PUSHER_AT_BOUNDARY = int(RolloutStatus.PUSHER_AT_BOUNDARY)

_EPS = 1e-12


@njit(cache=True)
def obb_contact(ax, ay, ac, asn, ahx, ahy, bx, by, bc, bsn, bhx, bhy, out):
    """Contact between oriented rectangles A and B by the separating axis test
    (each given by centre, cos and sin of its angle, and half sizes).

    Writes (depth, nx, ny, px, py, q1x, q1y, s1, q2x, q2y, s2) into ``out`` (11): n points
    from A into B, p is the depth-weighted centroid of the two clipped contact points
    q1, q2 whose penetration depths are s1, s2 (<= 0: not touching). Returns depth
    (<= 0: apart).
    """
    a0x, a0y, a1x, a1y = ac, asn, -asn, ac
    b0x, b0y, b1x, b1y = bc, bsn, -bsn, bc
    dx = bx - ax
    dy = by - ay
    best = 1e300
    bnx = 0.0
    bny = 0.0
    ref_is_a = True
    ref_axis = 0
    for k in range(4):
        if k == 0:
            nx, ny = a0x, a0y
        elif k == 1:
            nx, ny = a1x, a1y
        elif k == 2:
            nx, ny = b0x, b0y
        else:
            nx, ny = b1x, b1y
        ra = ahx * abs(a0x * nx + a0y * ny) + ahy * abs(a1x * nx + a1y * ny)
        rb = bhx * abs(b0x * nx + b0y * ny) + bhy * abs(b1x * nx + b1y * ny)
        d = dx * nx + dy * ny
        ov = ra + rb - abs(d)
        if ov <= 0.0:
            out[0] = ov
            return ov
        # prefer A's faces slightly for a stable reference choice
        score = ov if k < 2 else ov * 1.0005 + 1e-9
        if score < best:
            best = score
            sgn = 1.0 if d >= 0.0 else -1.0
            bnx = nx * sgn
            bny = ny * sgn
            ref_is_a = k < 2
            ref_axis = k % 2
    # reference box R (owner of the normal), incident box I; m: normal pointing R -> I
    if ref_is_a:
        rx, ry, rh0, rh1 = ax, ay, ahx, ahy
        r0x, r0y, r1x, r1y = a0x, a0y, a1x, a1y
        ix, iy, ih0, ih1 = bx, by, bhx, bhy
        i0x, i0y, i1x, i1y = b0x, b0y, b1x, b1y
        mx, my = bnx, bny
    else:
        rx, ry, rh0, rh1 = bx, by, bhx, bhy
        r0x, r0y, r1x, r1y = b0x, b0y, b1x, b1y
        ix, iy, ih0, ih1 = ax, ay, ahx, ahy
        i0x, i0y, i1x, i1y = a0x, a0y, a1x, a1y
        mx, my = -bnx, -bny
    if ref_axis == 0:
        rhn = rh0
        tx, ty, rht = r1x, r1y, rh1
    else:
        rhn = rh1
        tx, ty, rht = r0x, r0y, rh0
    # incident face: the face of I whose outward normal is most anti-parallel to m
    d0 = i0x * mx + i0y * my
    d1 = i1x * mx + i1y * my
    if abs(d0) >= abs(d1):
        s = -1.0 if d0 > 0 else 1.0
        fcx = ix + s * ih0 * i0x
        fcy = iy + s * ih0 * i0y
        ex, ey, eh = i1x, i1y, ih1
    else:
        s = -1.0 if d1 > 0 else 1.0
        fcx = ix + s * ih1 * i1x
        fcy = iy + s * ih1 * i1y
        ex, ey, eh = i0x, i0y, ih0
    p1x = fcx + eh * ex
    p1y = fcy + eh * ey
    p2x = fcx - eh * ex
    p2y = fcy - eh * ey
    # clip the incident edge to the reference face's side planes (along t)
    ct = rx * tx + ry * ty
    t1 = p1x * tx + p1y * ty - ct
    t2 = p2x * tx + p2y * ty - ct
    if abs(t2 - t1) > _EPS:
        lo = max(min(t1, t2), -rht)
        hi = min(max(t1, t2), rht)
        if lo > hi:
            lo = hi = max(min(0.0, max(t1, t2)), min(t1, t2))
        # parametrise p(t) along the edge
        u_lo = (lo - t1) / (t2 - t1)
        u_hi = (hi - t1) / (t2 - t1)
        q1x = p1x + (p2x - p1x) * u_lo
        q1y = p1y + (p2y - p1y) * u_lo
        q2x = p1x + (p2x - p1x) * u_hi
        q2y = p1y + (p2y - p1y) * u_hi
    else:
        q1x, q1y, q2x, q2y = p1x, p1y, p2x, p2y
    face = rx * mx + ry * my + rhn
    s1 = face - (q1x * mx + q1y * my)
    s2 = face - (q2x * mx + q2y * my)
    w1 = max(s1, 0.0)
    w2 = max(s2, 0.0)
    if w1 + w2 > _EPS:
        px = (w1 * q1x + w2 * q2x) / (w1 + w2)
        py = (w1 * q1y + w2 * q2y) / (w1 + w2)
        depth = max(s1, s2)
    else:
        px = 0.5 * (q1x + q2x)
        py = 0.5 * (q1y + q2y)
        depth = best
    depth = min(depth, best * 1.0005 + 1e-9)
    out[0] = depth
    out[1] = bnx
    out[2] = bny
    out[3] = px
    out[4] = py
    out[5] = q1x
    out[6] = q1y
    out[7] = s1
    out[8] = q2x
    out[9] = q2y
    out[10] = s2
    return depth


@njit(cache=True, inline="always")
def _move_block(pose, cs, j, rho2, nx, ny, px, py, amount):
    """Move block j so that its material point at p moves ``amount`` along n
    (linearised), split between translation and rotation by the block's mobility.
    ``cs`` caches cos and sin of every block's angle."""
    rx = px - pose[j, 0]
    ry = py - pose[j, 1]
    rn = rx * ny - ry * nx
    w = 1.0 + rn * rn / rho2[j]
    pose[j, 0] += nx * amount / w
    pose[j, 1] += ny * amount / w
    dth = rn * amount / (rho2[j] * w)
    if dth != 0.0:
        _rotate(pose, cs, j, dth)


@njit(cache=True, inline="always")
def _rotate(pose, cs, j, dth):
    """Turn block j by dth, updating its cached cos/sin (series; re-synced exactly
    after every step)."""
    pose[j, 2] += dth
    d2 = dth * dth
    cd = 1.0 - d2 * (0.5 - d2 / 24.0)
    sd = dth * (1.0 - d2 * (1.0 / 6.0 - d2 / 120.0))
    c0 = cs[j, 0]
    cs[j, 0] = c0 * cd - cs[j, 1] * sd
    cs[j, 1] = cs[j, 1] * cd + c0 * sd


@njit(cache=True, inline="always")
def _material_disp(pose, cs, prev, pcs, j, px, py, out2):
    """Displacement during this step of the material point of block j now at p
    (``pcs``: cos/sin of the angles at the start of the step)."""
    c = pcs[j, 0] * cs[j, 0] + pcs[j, 1] * cs[j, 1]  # cos(prev - now)
    s = pcs[j, 1] * cs[j, 0] - pcs[j, 0] * cs[j, 1]  # sin(prev - now)
    rx = px - pose[j, 0]
    ry = py - pose[j, 1]
    qx = prev[j, 0] + c * rx - s * ry
    qy = prev[j, 1] + s * rx + c * ry
    out2[0] = px - qx
    out2[1] = py - qy


@njit(cache=True)
def _resolve(pose, cs, prev, pcs, rho2, j, other, sign, m, mu, odx, ody, tmp2):
    """Project block j out of the contact manifold ``m`` (from :func:`obb_contact`;
    the normal into j is ``sign`` times m's normal) and apply friction.

    A line contact (both manifold points penetrating) whose segment spans the block's
    centre is solved as two points: the block translates and turns just enough to lie
    flush (two-point stable pushing: a flat push stays straight). Otherwise the contact
    acts at one point (the segment end nearest the centre, or the penetrating point)
    with the block's quasi-static mobility. (odx, ody) is the step displacement of the
    other body's material point, or, for a block ``other`` >= 0, computed here.
    """
    nx = sign * m[1]
    ny = sign * m[2]
    s1 = m[7]
    s2 = m[10]
    cx = pose[j, 0]
    cy = pose[j, 1]
    if s1 > 0.0 and s2 > 0.0:
        tx = -ny
        ty = nx
        t1 = (m[5] - cx) * tx + (m[6] - cy) * ty
        t2 = (m[8] - cx) * tx + (m[9] - cy) * ty
        if min(t1, t2) <= 0.0 <= max(t1, t2) and abs(t1 - t2) > 0.2 * math.sqrt(rho2[j]):
            r1n = (m[5] - cx) * ny - (m[6] - cy) * nx
            r2n = (m[8] - cx) * ny - (m[9] - cy) * nx
            th = (s1 - s2) / (r1n - r2n)
            tn = s1 - th * r1n
            pose[j, 0] += nx * tn
            pose[j, 1] += ny * tn
            if th != 0.0:
                _rotate(pose, cs, j, th)
            px = 0.5 * (m[5] + m[8])
            py = 0.5 * (m[6] + m[9])
            depth = max(s1, s2)
        else:
            if abs(t1) <= abs(t2):
                px, py, depth = m[5], m[6], s1
            else:
                px, py, depth = m[8], m[9], s2
            _move_block(pose, cs, j, rho2, nx, ny, px, py, depth)
    else:
        if s1 >= s2:
            px, py = m[5], m[6]
        else:
            px, py = m[8], m[9]
        depth = m[0]
        _move_block(pose, cs, j, rho2, nx, ny, px, py, depth)
    if mu <= 0.0:
        return
    _material_disp(pose, cs, prev, pcs, j, px, py, tmp2)
    if other >= 0:
        jx, jy = tmp2[0], tmp2[1]
        _material_disp(pose, cs, prev, pcs, other, px, py, tmp2)
        odx, ody = tmp2[0], tmp2[1]
        tmp2[0], tmp2[1] = jx, jy
    tx = -ny
    ty = nx
    slip = (tmp2[0] - odx) * tx + (tmp2[1] - ody) * ty
    cap = mu * depth
    corr = -slip
    if corr > cap:
        corr = cap
    elif corr < -cap:
        corr = -cap
    _move_block(pose, cs, j, rho2, tx, ty, px, py, corr)


@njit(cache=True)
def _next_contact_gap(pose, cs, half, rad, ppx, ppy, vx, vy, pht, phl):
    """Pusher travel (>= 0) before it can touch any block (conservative)."""
    gap = 1e300
    lx = -vy
    ly = vx
    for j in range(pose.shape[0]):
        cx = pose[j, 0] - ppx
        cy = pose[j, 1] - ppy
        along = cx * vx + cy * vy
        lat = cx * lx + cy * ly
        if along + rad[j] < -pht or abs(lat) > phl + rad[j]:
            continue  # behind the pusher or outside its lateral band
        a0x, a0y, a1x, a1y = cs[j, 0], cs[j, 1], -cs[j, 1], cs[j, 0]
        ea = half[j, 0] * abs(a0x * vx + a0y * vy) + half[j, 1] * abs(a1x * vx + a1y * vy)
        el = half[j, 0] * abs(a0x * lx + a0y * ly) + half[j, 1] * abs(a1x * lx + a1y * ly)
        if abs(lat) > phl + el or along + ea < -pht:
            continue
        g = along - ea - pht
        if g < gap:
            gap = g
    if gap < 0.0:
        gap = 0.0
    return gap


@njit(cache=True, inline="always")
def _activate(j, pose, cs, prev, pcs, is_active, active, n_active):
    """Add block j to the moving set, remembering its pose at the start of the step."""
    is_active[j] = True
    active[n_active] = j
    prev[j, 0] = pose[j, 0]
    prev[j, 1] = pose[j, 1]
    prev[j, 2] = pose[j, 2]
    pcs[j, 0] = cs[j, 0]
    pcs[j, 1] = cs[j, 1]
    return n_active + 1


@njit(cache=True)
def push_rollout(pose_in, half, rad, rho2, ga, sx, sy, vx, vy, max_dist, pht, phl,
                 bounds, step, iterations, mu_pusher, mu_block, greedy, track_cost,
                 out_pose, stats):
    """Roll out one straight push from pusher centre (sx, sy) along unit (vx, vy).

    The pusher's half thickness ``pht`` is along v, half length ``phl`` across it.
    Greedy: the push is executed up to the point of minimum cost along its path
    (the steering function); otherwise in full. ``bounds`` holds the pusher's
    region (xmin, xmax, ymin, ymax) and then the blocks' region (the same four); a
    push stops early where the pusher would leave its region or a block its own (a
    block already reaching past it, e.g. after the end-of-push settling, may move as
    long as it does not reach further out).

    Writes the resulting state into ``out_pose`` and returns
    (cost, distance travelled, status). ``stats`` accumulates
    [substeps simulated, cost evaluations]. ``track_cost`` False skips cost
    evaluation entirely (cost returned as NaN; greedy must track).
    """
    n = pose_in.shape[0]
    pose = pose_in.copy()
    out_pose[:, :] = pose_in
    xmin, xmax, ymin, ymax = bounds[0], bounds[1], bounds[2], bounds[3]
    bxmin, bxmax, bymin, bymax = bounds[4], bounds[5], bounds[6], bounds[7]
    pth = math.atan2(vy, vx)
    pc = math.cos(pth)
    psn = math.sin(pth)
    prad = math.sqrt(pht * pht + phl * phl)
    cs = np.empty((n, 2))
    exc0 = np.empty(n)  # how far each block already reaches past the blocks' region
    for j in range(n):
        cs[j, 0] = math.cos(pose[j, 2])
        cs[j, 1] = math.sin(pose[j, 2])
        exc0[j] = _excursion(pose, half, cs, j, bxmin, bxmax, bymin, bymax) + 1e-9
    tmp = np.empty(11)
    tmp2 = np.empty(2)
    ngroups = len(ga.unlimited)
    gcost = np.zeros(ngroups)
    moved = np.zeros(n, dtype=np.bool_)
    bval = np.empty(n)
    tu = np.empty(len(ga.members) + ngroups)
    tv = np.empty(len(ga.slots) + ngroups)
    tassign = np.empty(len(ga.members), dtype=np.int64)
    cost0 = 0.0
    if track_cost:
        cost0 = tracker_init(pose, ga, bval, tu, tv, tassign, gcost)
        stats[1] += 1
    best_cost = cost0
    best_dist = 0.0
    best_px = sx
    best_py = sy
    # start must be collision-free
    for j in range(n):
        ddx = pose[j, 0] - sx
        ddy = pose[j, 1] - sy
        if ddx * ddx + ddy * ddy < (prad + rad[j]) ** 2:
            if obb_contact(sx, sy, pc, psn, pht, phl, pose[j, 0], pose[j, 1], cs[j, 0], cs[j, 1],
                           half[j, 0], half[j, 1], tmp) > 1e-9:
                return (cost0 if track_cost else math.nan), 0.0, STATUS_START_IN_COLLISION
    # pusher may not leave the workspace: cap the travel
    ext_x = pht * abs(vx) + phl * abs(vy)
    ext_y = pht * abs(vy) + phl * abs(vx)
    cap = max_dist
    if vx > _EPS:
        cap = min(cap, (xmax - ext_x - sx) / vx)
    elif vx < -_EPS:
        cap = min(cap, (xmin + ext_x - sx) / vx)
    if vy > _EPS:
        cap = min(cap, (ymax - ext_y - sy) / vy)
    elif vy < -_EPS:
        cap = min(cap, (ymin + ext_y - sy) / vy)
    status = STATUS_OK
    if cap < max_dist - 1e-9:
        status = STATUS_PUSHER_AT_BOUNDARY
    if cap < 0.0:
        cap = 0.0

    prev = pose.copy()
    pcs = cs.copy()
    converged = 1e-6 * step
    active = np.empty(n, dtype=np.int64)
    is_active = np.zeros(n, dtype=np.bool_)
    n_active = 0
    travelled = 0.0
    ppx = sx
    ppy = sy
    quiet = True  # nothing moved in the last step
    while travelled < cap - 1e-12:
        ds = step
        if quiet:
            gap = _next_contact_gap(pose, cs, half, rad, ppx, ppy, vx, vy, pht, phl)
            if gap > step:
                ds = gap - 0.5 * step
        if travelled + ds > cap:
            ds = cap - travelled
        travelled += ds
        ppx = sx + vx * travelled
        ppy = sy + vy * travelled
        stats[0] += 1
        for k in range(n_active):
            j = active[k]
            prev[j, 0] = pose[j, 0]
            prev[j, 1] = pose[j, 1]
            prev[j, 2] = pose[j, 2]
            pcs[j, 0] = cs[j, 0]
            pcs[j, 1] = cs[j, 1]
        pdx = vx * ds
        pdy = vy * ds
        for it in range(iterations):
            worst = 0.0
            # pusher against every block
            for j in range(n):
                ddx = pose[j, 0] - ppx
                ddy = pose[j, 1] - ppy
                if ddx * ddx + ddy * ddy >= (prad + rad[j]) ** 2:
                    continue
                d = obb_contact(ppx, ppy, pc, psn, pht, phl, pose[j, 0], pose[j, 1], cs[j, 0], cs[j, 1],
                                half[j, 0], half[j, 1], tmp)
                if d <= 0.0:
                    continue
                worst = max(worst, d)
                if not is_active[j]:
                    n_active = _activate(j, pose, cs, prev, pcs, is_active, active, n_active)
                _resolve(pose, cs, prev, pcs, rho2, j, -1, 1.0, tmp, mu_pusher, pdx, pdy, tmp2)
            # moving blocks against every block
            k = 0
            while k < n_active:
                a = active[k]
                k += 1
                for b in range(n):
                    if b == a:
                        continue
                    ddx = pose[b, 0] - pose[a, 0]
                    ddy = pose[b, 1] - pose[a, 1]
                    rr = rad[a] + rad[b]
                    if ddx * ddx + ddy * ddy >= rr * rr:
                        continue
                    d = obb_contact(pose[a, 0], pose[a, 1], cs[a, 0], cs[a, 1], half[a, 0], half[a, 1],
                                    pose[b, 0], pose[b, 1], cs[b, 0], cs[b, 1], half[b, 0], half[b, 1], tmp)
                    if d <= 0.0:
                        continue
                    worst = max(worst, d)
                    if tmp[1] * vx + tmp[2] * vy >= 0.0:
                        mover, other, sign = b, a, 1.0
                    else:
                        mover, other, sign = a, b, -1.0
                    if not is_active[mover]:
                        n_active = _activate(mover, pose, cs, prev, pcs, is_active, active, n_active)
                    _resolve(pose, cs, prev, pcs, rho2, mover, other, sign, tmp, mu_block, 0.0, 0.0, tmp2)
            if worst <= converged:
                break  # every contact already resolved: more iterations change nothing
        # no motion against the push; bounds; what moved
        quiet = True
        out = False
        for k in range(n_active):
            j = active[k]
            mx = pose[j, 0] - prev[j, 0]
            my = pose[j, 1] - prev[j, 1]
            back = mx * vx + my * vy
            if back < 0.0:
                pose[j, 0] -= back * vx
                pose[j, 1] -= back * vy
                mx -= back * vx
                my -= back * vy
            cs[j, 0] = math.cos(pose[j, 2])
            cs[j, 1] = math.sin(pose[j, 2])
            if abs(mx) + abs(my) + abs(pose[j, 2] - prev[j, 2]) > 1e-12:
                quiet = False
                moved[j] = True
            if _excursion(pose, half, cs, j, bxmin, bxmax, bymin, bymax) > exc0[j]:
                out = True  # past the region, or further past it than before the push
        if out:
            status = STATUS_BLOCK_OUT_OF_BOUNDS
            travelled -= ds
            break
        # the step is accepted
        if track_cost and greedy and not quiet:
            c = tracker_update(pose, ga, moved, bval, tu, tv, tassign, gcost)
            stats[1] += 1
            if c < best_cost - 1e-12:
                best_cost = c
                best_dist = travelled
                best_px = ppx
                best_py = ppy
                out_pose[:, :] = pose
        # blocks that stopped moving leave the active set
        if quiet:
            for k in range(n_active):
                is_active[active[k]] = False
            n_active = 0
    if greedy:
        if not track_cost:
            return math.nan, 0.0, status
        _settle(out_pose, half, rad, rho2, best_px, best_py, vx, vy, pc, psn, pht, phl, prad, tmp)
        return _cost(out_pose, ga, stats), best_dist, status
    if status == STATUS_BLOCK_OUT_OF_BOUNDS:
        # an invalid random push: report where it stopped, leave the state unchanged
        return (cost0 if track_cost else math.nan), travelled, status
    out_pose[:, :] = pose
    _settle(out_pose, half, rad, rho2, ppx, ppy, vx, vy, pc, psn, pht, phl, prad, tmp)
    if track_cost:
        return _cost(out_pose, ga, stats), travelled, status
    return math.nan, travelled, status


@njit(cache=True)
def _excursion(pose, half, cs, j, bxmin, bxmax, bymin, bymax):
    """How far block j's bounding box reaches outside the region (0 if inside)."""
    ex = half[j, 0] * abs(cs[j, 0]) + half[j, 1] * abs(cs[j, 1])
    ey = half[j, 0] * abs(cs[j, 1]) + half[j, 1] * abs(cs[j, 0])
    return max(0.0, bxmin - (pose[j, 0] - ex), pose[j, 0] + ex - bxmax, bymin - (pose[j, 1] - ey),
               pose[j, 1] + ey - bymax)


@njit(cache=True)
def _cost(pose, ga, stats):
    stats[1] += 1
    c = 0.0
    for g in range(len(ga.unlimited)):
        c += group_cost(pose, ga, g)
    return c


@njit(cache=True)
def _settle(pose, half, rad, rho2, ppx, ppy, vx, vy, pc, psn, pht, phl, prad, tmp):
    """Remove residual overlaps at the end of a push (pusher fixed): each overlap is
    undone by translating one block along the contact normal (the one ahead along v,
    as during the push), or, for a sideways contact, both blocks apart across v."""
    n = pose.shape[0]
    cs = np.empty((n, 2))
    for j in range(n):
        cs[j, 0] = math.cos(pose[j, 2])
        cs[j, 1] = math.sin(pose[j, 2])
    for it in range(64):
        worst = 0.0
        for j in range(n):
            ddx = pose[j, 0] - ppx
            ddy = pose[j, 1] - ppy
            if ddx * ddx + ddy * ddy < (prad + rad[j]) ** 2:
                d = obb_contact(ppx, ppy, pc, psn, pht, phl, pose[j, 0], pose[j, 1], cs[j, 0], cs[j, 1],
                                half[j, 0], half[j, 1], tmp)
                if d > 1e-9:
                    pose[j, 0] += tmp[1] * d
                    pose[j, 1] += tmp[2] * d
                    worst = max(worst, d)
        for a in range(n):
            for b in range(a + 1, n):
                ddx = pose[b, 0] - pose[a, 0]
                ddy = pose[b, 1] - pose[a, 1]
                rr = rad[a] + rad[b]
                if ddx * ddx + ddy * ddy >= rr * rr:
                    continue
                d = obb_contact(pose[a, 0], pose[a, 1], cs[a, 0], cs[a, 1], half[a, 0], half[a, 1],
                                pose[b, 0], pose[b, 1], cs[b, 0], cs[b, 1], half[b, 0], half[b, 1], tmp)
                if d > 1e-9:
                    nv = tmp[1] * vx + tmp[2] * vy
                    if abs(nv) < 0.2:
                        # a sideways contact (a block squeezed between others): push both
                        # apart across v only, so that neither moves against the push
                        sx_ = tmp[1] - nv * vx
                        sy_ = tmp[2] - nv * vy
                        scale = 0.5 * d / (sx_ * tmp[1] + sy_ * tmp[2])
                        pose[b, 0] += sx_ * scale
                        pose[b, 1] += sy_ * scale
                        pose[a, 0] -= sx_ * scale
                        pose[a, 1] -= sy_ * scale
                    else:
                        k = b if nv >= 0.0 else a
                        sgn = 1.0 if k == b else -1.0
                        pose[k, 0] += sgn * tmp[1] * d
                        pose[k, 1] += sgn * tmp[2] * d
                    worst = max(worst, d)
        if worst <= 1e-9:
            break


@njit(cache=True)
def push_batch(pose_in, half, rad, rho2, ga, starts, dirs, max_dists, greedy, pht, phl, bounds,
               step, iterations, mu_pusher, mu_block, out_poses, out_cost, out_dist, out_status, stats):
    """Roll out B pushes from the same state (see :func:`push_rollout`)."""
    for i in range(starts.shape[0]):
        c, d, s = push_rollout(pose_in, half, rad, rho2, ga, starts[i, 0], starts[i, 1], dirs[i, 0],
                               dirs[i, 1], max_dists[i], pht, phl, bounds, step, iterations,
                               mu_pusher, mu_block, greedy[i], True, out_poses[i], stats)
        out_cost[i] = c
        out_dist[i] = d
        out_status[i] = s
