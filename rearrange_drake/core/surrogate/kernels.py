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
re-evaluating only the goal groups whose blocks moved. With many blocks
(``GRID_MIN_BLOCKS``) contact candidates come from a uniform grid of the start poses plus
the blocks touched so far, in id order, so the result is bit-identical to checking every
pair (``benchmarks/rollout_speed.md``).
"""

from __future__ import annotations

import math

import numpy as np

from ..goals import group_cost, tracker_init, tracker_update
from ..jit import njit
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


GRID_MIN_BLOCKS = 48  # from this many blocks on, contact candidates come from a uniform grid


@njit(cache=True)
def _grid_build(pose, n, cell, cells_x, cells_y, x0, y0, cell_start, cell_items):
    """Counting sort of the blocks by grid cell of their centres (``cell_start``: ptr array,
    ``cell_items``: block ids by cell, ascending within a cell)."""
    cell_start[:] = 0
    for j in range(n):
        cx = min(cells_x - 1, max(0, int((pose[j, 0] - x0) / cell)))
        cy = min(cells_y - 1, max(0, int((pose[j, 1] - y0) / cell)))
        cell_start[cy * cells_x + cx + 1] += 1
    for c in range(cells_x * cells_y):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    for j in range(n):
        cx = min(cells_x - 1, max(0, int((pose[j, 0] - x0) / cell)))
        cy = min(cells_y - 1, max(0, int((pose[j, 1] - y0) / cell)))
        c = cy * cells_x + cx
        cell_items[fill[c]] = j
        fill[c] += 1


@njit(cache=True)
def _gather(pose, x, y, r, grid_geom, cell_start, cell_items, touched, tlist, nt, cand):
    """Ids, ascending, of every block whose centre may lie within ``r`` of (x, y): the untouched
    blocks (still at the poses the grid was built from) in the cells the disc overlaps, and the
    touched blocks (``tlist[:nt]``: blocks that may have moved since) within ``r`` now. Returns
    how many."""
    cell, x0, y0 = grid_geom[0], grid_geom[1], grid_geom[2]
    cells_x, cells_y = int(grid_geom[3]), int(grid_geom[4])
    m = 0
    ax = min(cells_x - 1, max(0, int((x - r - x0) / cell)))
    bx = min(cells_x - 1, max(0, int((x + r - x0) / cell)))
    ay = min(cells_y - 1, max(0, int((y - r - y0) / cell)))
    by = min(cells_y - 1, max(0, int((y + r - y0) / cell)))
    for cy in range(ay, by + 1):
        for cx in range(ax, bx + 1):
            c = cy * cells_x + cx
            for q in range(cell_start[c], cell_start[c + 1]):
                j = cell_items[q]
                if not touched[j]:
                    cand[m] = j
                    m += 1
    for q in range(nt):
        j = tlist[q]
        dx = pose[j, 0] - x
        dy = pose[j, 1] - y
        if dx * dx + dy * dy <= r * r:
            cand[m] = j
            m += 1
    # insertion sort: the lists are short, and contacts must be resolved in id order
    for i in range(1, m):
        v = cand[i]
        k = i - 1
        while k >= 0 and cand[k] > v:
            cand[k + 1] = cand[k]
            k -= 1
        cand[k + 1] = v
    return m


@njit(cache=True, inline="always")
def _touch(j, touched, tlist, nt):
    """Add block j to the touched list (blocks that may have left their start poses); returns
    the list's new length."""
    if not touched[j]:
        touched[j] = True
        tlist[nt] = j
        nt += 1
    return nt


@njit(cache=True)
def _gather_after(pose, a, b, r, grid_geom, cell_start, cell_items, touched, tlist, nt, cand):
    """Candidates (see :func:`_gather`) within ``r`` of block ``a``'s centre: (how many, the
    index of the first one with an id above ``b``, where a pass over them goes on)."""
    m = _gather(pose, pose[a, 0], pose[a, 1], r, grid_geom, cell_start, cell_items, touched, tlist, nt, cand)
    q = 0
    while q < m and cand[q] <= b:
        q += 1
    return m, q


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
    # contact candidates: every block, or (many blocks) those near the query point from a grid
    # of the start poses plus the blocks touched since (the only ones that may have moved)
    cand = np.arange(n)
    use_grid = n >= GRID_MIN_BLOCKS
    touched = np.zeros(n, dtype=np.bool_)
    tlist = np.empty(n, dtype=np.int64)
    nt = 0
    rmax = 0.0
    for j in range(n):
        rmax = max(rmax, rad[j])
    slack = step + 1e-9  # a block moves this far during one pass before its candidates are gathered again
    grid_geom = np.empty(5)
    anchor_x = 0.0
    anchor_y = 0.0
    cell_start = np.zeros(1, dtype=np.int64)
    cell_items = np.empty(0, dtype=np.int64)
    if use_grid:
        gx0 = pose[0, 0]
        gx1 = pose[0, 0]
        gy0 = pose[0, 1]
        gy1 = pose[0, 1]
        for j in range(n):
            gx0 = min(gx0, pose[j, 0])
            gx1 = max(gx1, pose[j, 0])
            gy0 = min(gy0, pose[j, 1])
            gy1 = max(gy1, pose[j, 1])
        cell = 2.0 * rmax
        cells_x = min(256, int((gx1 - gx0) / cell) + 1)
        cells_y = min(256, int((gy1 - gy0) / cell) + 1)
        cell = max(cell, (gx1 - gx0) / cells_x * (1.0 + 1e-9), (gy1 - gy0) / cells_y * (1.0 + 1e-9))
        grid_geom[0] = cell
        grid_geom[1] = gx0
        grid_geom[2] = gy0
        grid_geom[3] = cells_x
        grid_geom[4] = cells_y
        cell_start = np.zeros(cells_x * cells_y + 1, dtype=np.int64)
        cell_items = np.empty(n, dtype=np.int64)
        _grid_build(pose, n, cell, cells_x, cells_y, gx0, gy0, cell_start, cell_items)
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
            m = n
            if use_grid:
                m = _gather(pose, ppx, ppy, prad + rmax, grid_geom, cell_start, cell_items, touched, tlist, nt, cand)
            for q in range(m):
                j = cand[q]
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
                    nt = _touch(j, touched, tlist, nt)
                _resolve(pose, cs, prev, pcs, rho2, j, -1, 1.0, tmp, mu_pusher, pdx, pdy, tmp2)
            # moving blocks against every block
            k = 0
            while k < n_active:
                a = active[k]
                k += 1
                m = n
                if use_grid:
                    m = _gather(pose, pose[a, 0], pose[a, 1], rad[a] + rmax + slack, grid_geom, cell_start, cell_items,
                                touched, tlist, nt, cand)
                    anchor_x = pose[a, 0]
                    anchor_y = pose[a, 1]
                q = 0
                while q < m:
                    b = cand[q]
                    q += 1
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
                        nt = _touch(mover, touched, tlist, nt)
                    _resolve(pose, cs, prev, pcs, rho2, mover, other, sign, tmp, mu_block, 0.0, 0.0, tmp2)
                    if use_grid and mover == a:
                        ex = pose[a, 0] - anchor_x
                        ey = pose[a, 1] - anchor_y
                        if ex * ex + ey * ey > slack * slack:
                            # a moved far: gather again around it, going on after b
                            m, q = _gather_after(pose, a, b, rad[a] + rmax + slack, grid_geom, cell_start,
                                                 cell_items, touched, tlist, nt, cand)
                            anchor_x = pose[a, 0]
                            anchor_y = pose[a, 1]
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
        _settle(out_pose, half, rad, rho2, best_px, best_py, vx, vy, pc, psn, pht, phl, prad, tmp,
                use_grid, grid_geom, cell_start, cell_items, touched, tlist, nt, cand, rmax)
        return _cost(out_pose, ga, stats), best_dist, status
    if status == STATUS_BLOCK_OUT_OF_BOUNDS:
        # an invalid random push: report where it stopped, leave the state unchanged
        return (cost0 if track_cost else math.nan), travelled, status
    out_pose[:, :] = pose
    _settle(out_pose, half, rad, rho2, ppx, ppy, vx, vy, pc, psn, pht, phl, prad, tmp,
            use_grid, grid_geom, cell_start, cell_items, touched, tlist, nt, cand, rmax)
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
def _settle(pose, half, rad, rho2, ppx, ppy, vx, vy, pc, psn, pht, phl, prad, tmp,
            use_grid, grid_geom, cell_start, cell_items, touched, tlist, nt, cand, rmax):
    """Remove residual overlaps at the end of a push (pusher fixed): each overlap is
    undone by translating one block along the contact normal (the one ahead along v,
    as during the push), or, for a sideways contact, both blocks apart across v.

    With ``use_grid``, contact candidates come from the rollout's grid (blocks not in
    ``tlist[:nt]`` are still at the poses it was built from); blocks moved here join the list."""
    n = pose.shape[0]
    cs = np.empty((n, 2))
    for j in range(n):
        cs[j, 0] = math.cos(pose[j, 2])
        cs[j, 1] = math.sin(pose[j, 2])
    slack = 1e-3 * rmax
    for it in range(64):
        worst = 0.0
        m = n
        if use_grid:
            m = _gather(pose, ppx, ppy, prad + rmax, grid_geom, cell_start, cell_items, touched, tlist, nt, cand)
        for q in range(m):
            j = cand[q] if use_grid else q
            ddx = pose[j, 0] - ppx
            ddy = pose[j, 1] - ppy
            if ddx * ddx + ddy * ddy < (prad + rad[j]) ** 2:
                d = obb_contact(ppx, ppy, pc, psn, pht, phl, pose[j, 0], pose[j, 1], cs[j, 0], cs[j, 1],
                                half[j, 0], half[j, 1], tmp)
                if d > 1e-9:
                    pose[j, 0] += tmp[1] * d
                    pose[j, 1] += tmp[2] * d
                    worst = max(worst, d)
                    if use_grid:
                        nt = _touch(j, touched, tlist, nt)
        for a in range(n):
            q = a + 1
            m = n
            anchor_x = pose[a, 0]
            anchor_y = pose[a, 1]
            if use_grid:
                m, q = _gather_after(pose, a, a, rad[a] + rmax + slack, grid_geom, cell_start, cell_items,
                                     touched, tlist, nt, cand)
            while q < m:
                b = cand[q] if use_grid else q
                q += 1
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
                        k = -1  # both moved
                    else:
                        k = b if nv >= 0.0 else a
                        sgn = 1.0 if k == b else -1.0
                        pose[k, 0] += sgn * tmp[1] * d
                        pose[k, 1] += sgn * tmp[2] * d
                    worst = max(worst, d)
                    if use_grid:
                        if k != b:  # a moved (alone, or both apart)
                            nt = _touch(a, touched, tlist, nt)
                        if k != a:
                            nt = _touch(b, touched, tlist, nt)
                        ex = pose[a, 0] - anchor_x
                        ey = pose[a, 1] - anchor_y
                        if (k == -1 or k == a) and ex * ex + ey * ey > slack * slack:
                            # a moved: gather again around it, going on after b
                            m, q = _gather_after(pose, a, b, rad[a] + rmax + slack, grid_geom, cell_start,
                                                 cell_items, touched, tlist, nt, cand)
                            anchor_x = pose[a, 0]
                            anchor_y = pose[a, 1]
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
