"""Plain numpy/scipy reference implementations that the native kernels are tested against.

Each is written for clarity, not speed, and follows the documented semantics of the
kernel it checks.
"""

from __future__ import annotations

import numpy as np

# ---------------------------------------------------------------- voxel


#: bad (N, 3) point inputs of the native wrappers and the error each must name
BAD_POINTS = [
    (np.zeros((10, 2)), "shape"),
    (np.zeros(10), "shape"),
    (np.array([[0.0, np.nan, 1.0]]), "NaN"),
    (np.array([[0.0, np.inf, 1.0]]), "NaN or inf"),
    (np.array([["a", "b", "c"]]), "xyz"),
]


def voxelize_ref(xyz: np.ndarray, size: float, origin=None):
    """np.floor + np.unique(axis=0). Returns (inverse, coords, counts, means, origin)."""
    x = np.asarray(xyz, dtype=np.float64)
    if origin is None:
        base = np.floor(x.min(axis=0) / size) if len(x) else np.zeros(3)
        cells = np.floor(x / size) - base
        origin = base * size
    else:
        origin = np.asarray(origin, dtype=np.float64)
        cells = np.floor((x - origin) / size)
    cells = cells.astype(np.int64)
    coords, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    means = np.zeros((len(coords), 3))
    np.add.at(means, inverse, x)
    means /= np.maximum(counts, 1)[:, None]
    return inverse, coords, counts, means, origin


def voxel_majority_ref(labels: np.ndarray, inverse: np.ndarray, m: int) -> np.ndarray:
    out = np.full(m, -1, dtype=np.int64)
    for v in range(m):
        lab = labels[(inverse == v) & (labels >= 0)]
        if len(lab):
            vals, cnt = np.unique(lab, return_counts=True)
            out[v] = vals[np.argmax(cnt)]
    return out


# ---------------------------------------------------------------- neighbors


def knn_brute_ref(xyz, k, max_radius=np.inf, query=None, chunk=256):
    """Brute-force kNN in float64: every squared distance dx^2 + dy^2 + dz^2, rows ordered
    by (d^2, index) with a stable argsort. Self excluded unless ``query`` is given.
    Returns (indices (Q,k) int64 with -1 padding, distances (Q,k) float32 with inf)."""
    p = np.asarray(xyz, dtype=np.float64)
    q = p if query is None else np.asarray(query, dtype=np.float64)
    nq = len(q)
    idx = np.full((nq, k), -1, dtype=np.int64)
    dist = np.full((nq, k), np.inf, dtype=np.float32)
    r2 = np.inf if np.isinf(max_radius) else max_radius * max_radius
    for s in range(0, nq, chunk):
        qs = q[s : s + chunk]
        d2 = (
            (qs[:, None, 0] - p[None, :, 0]) ** 2
            + (qs[:, None, 1] - p[None, :, 1]) ** 2
            + (qs[:, None, 2] - p[None, :, 2]) ** 2
        )
        valid = d2 <= r2
        if query is None:
            rows = np.arange(len(qs))
            valid[rows, s + rows] = False
        d2 = np.where(valid, d2, np.inf)
        order = np.argsort(d2, axis=1, kind="stable")[:, :k]
        take = np.take_along_axis(valid, order, axis=1)
        dd = np.take_along_axis(d2, order, axis=1)
        m = order.shape[1]
        idx[s : s + chunk, :m] = np.where(take, order, -1)
        dist[s : s + chunk, :m] = np.where(take, np.sqrt(dd), np.inf).astype(np.float32)
    return idx, dist


def knn_ckdtree_ref(xyz, k, workers=1):
    """scipy cKDTree query for k+1 neighbours minus the first column (the point itself
    for clouds without duplicates). Returns (indices int64, distances float64)."""
    from scipy.spatial import cKDTree

    p = np.asarray(xyz, dtype=np.float64)
    d, i = cKDTree(p).query(p, k + 1, workers=workers)
    return i[:, 1:].astype(np.int64), d[:, 1:]


def symmetric_edges_ref(indices):
    """Set of undirected pairs (min, max) from a neighbour table, sorted."""
    ind = np.asarray(indices)
    rows = np.repeat(np.arange(len(ind)), ind.shape[1]) if ind.size else np.zeros(0, dtype=np.int64)
    cols = ind.reshape(-1)
    keep = (cols >= 0) & (cols != rows)
    a = np.minimum(rows[keep], cols[keep])
    b = np.maximum(rows[keep], cols[keep])
    if len(a) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    return np.unique(np.stack([a, b], axis=1), axis=0).astype(np.int64)


# ---------------------------------------------------------------- bev


def rasterize_bev_ref(xyz, pixel_size, bounds=None, attrs=None):
    """np.floor pixel coordinates + np.maximum.at / np.minimum.at / np.add.at.

    Returns (image (H, W, 3 + C) float32, pixel_index (N,) int64, bounds).
    """
    x = np.asarray(xyz, dtype=np.float64)
    if bounds is None:
        bounds = (x[:, 0].min(), x[:, 1].min(), x[:, 0].max(), x[:, 1].max())
    xmin, ymin, xmax, ymax = map(float, bounds)
    w = max(1, int(np.ceil((xmax - xmin) / pixel_size - 1e-9)))
    h = max(1, int(np.ceil((ymax - ymin) / pixel_size - 1e-9)))
    a = (
        np.zeros((len(x), 0))
        if attrs is None
        else np.asarray(attrs, dtype=np.float64).reshape(len(x), -1)
    )
    c = a.shape[1]
    inside = (x[:, 0] >= xmin) & (x[:, 0] <= xmax) & (x[:, 1] >= ymin) & (x[:, 1] <= ymax)
    col = np.clip(np.floor((x[:, 0] - xmin) / pixel_size), 0, w - 1).astype(np.int64)
    row = np.clip(np.floor((ymax - x[:, 1]) / pixel_size), 0, h - 1).astype(np.int64)
    pix = np.where(inside, row * w + col, -1)
    p = pix[inside]
    z = x[inside, 2].astype(np.float32)
    zmax = np.full(h * w, -np.inf, np.float32)
    zmin = np.full(h * w, np.inf, np.float32)
    np.maximum.at(zmax, p, z)
    np.minimum.at(zmin, p, z)
    count = np.bincount(p, minlength=h * w)
    sums = np.zeros((h * w, c))
    np.add.at(sums, p, a[inside])  # ascending point order, like the kernel
    img = np.full((h * w, 3 + c), np.nan, np.float32)
    occ = count > 0
    img[:, 2] = count
    img[occ, 0] = zmax[occ]
    img[occ, 1] = zmin[occ]
    img[occ, 3:] = (sums[occ] / count[occ, None]).astype(np.float32)
    return img.reshape(h, w, 3 + c), pix, (xmin, ymin, xmax, ymax)


def hillshade_ref(z, valid, pixel_size, azimuth=315.0, altitude=45.0):
    """Loop version: central differences, one-sided next to gaps/edges, 0 without neighbours."""
    z = np.asarray(z, dtype=np.float64)
    h, w = z.shape
    az, alt = np.radians(azimuth), np.radians(altitude)
    lx, ly, lz = np.cos(alt) * np.sin(az), np.cos(alt) * np.cos(az), np.sin(alt)
    out = np.zeros((h, w))
    for r in range(h):
        for q in range(w):
            if not valid[r, q]:
                continue
            west = q > 0 and valid[r, q - 1]
            east = q + 1 < w and valid[r, q + 1]
            north = r > 0 and valid[r - 1, q]
            south = r + 1 < h and valid[r + 1, q]
            if west and east:
                dx = (z[r, q + 1] - z[r, q - 1]) / (2 * pixel_size)
            elif east:
                dx = (z[r, q + 1] - z[r, q]) / pixel_size
            elif west:
                dx = (z[r, q] - z[r, q - 1]) / pixel_size
            else:
                dx = 0.0
            if north and south:
                dy = (z[r - 1, q] - z[r + 1, q]) / (2 * pixel_size)
            elif north:
                dy = (z[r - 1, q] - z[r, q]) / pixel_size
            elif south:
                dy = (z[r, q] - z[r + 1, q]) / pixel_size
            else:
                dy = 0.0
            out[r, q] = np.clip((-dx * lx - dy * ly + lz) / np.sqrt(1 + dx * dx + dy * dy), 0, 1)
    return out


# ---------------------------------------------------------------- regions


def renumber_by_first_ref(ids: np.ndarray) -> np.ndarray:
    """Ids >= 0 renumbered 0..K-1 in order of first appearance; negatives -> -1."""
    out = np.full(len(ids), -1, dtype=np.int64)
    table: dict[int, int] = {}
    for i, v in enumerate(np.asarray(ids).tolist()):
        if v >= 0:
            out[i] = table.setdefault(v, len(table))
    return out


def split_components_ref(edges: np.ndarray, region: np.ndarray, label: np.ndarray) -> np.ndarray:
    """scipy connected_components on the edges joining nodes of equal (region, label)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(region)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    keep = (
        (region[e[:, 0]] == region[e[:, 1]])
        & (label[e[:, 0]] == label[e[:, 1]])
        & (region[e[:, 0]] >= 0)
    )
    e = e[keep]
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    comp = np.where(region >= 0, comp, -1)
    return renumber_by_first_ref(comp)


def merge_small_ref(
    edges: np.ndarray, region: np.ndarray, label: np.ndarray, min_size: int
) -> np.ndarray:
    """The documented rule of ops.merge_small as a slow loop: repeatedly take the small
    region of smallest (size, id) that has a same-label neighbour and merge it into the
    neighbour with the most connecting edges (ties: larger, then smaller id)."""
    rid = renumber_by_first_ref(region)
    n_reg = int(rid.max()) + 1 if len(rid) and rid.max() >= 0 else 0
    rlabel = {}
    for r in range(n_reg):
        vals, cnt = np.unique(label[rid == r], return_counts=True)
        rlabel[r] = int(vals[np.argmax(cnt)])  # np.unique sorts: ties -> smallest
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    cur = rid.copy()
    while True:
        sizes = {r: int((cur == r).sum()) for r in np.unique(cur[cur >= 0]).tolist()}
        conn: dict[tuple[int, int], int] = {}
        for u, v in e.tolist():
            a, b = int(cur[u]), int(cur[v])
            if a < 0 or b < 0 or a == b or rlabel[a] != rlabel[b]:
                continue
            conn[(a, b)] = conn.get((a, b), 0) + 1
            conn[(b, a)] = conn.get((b, a), 0) + 1
        cands = [r for r, s in sizes.items() if s < min_size and any(k[0] == r for k in conn)]
        if not cands:
            break
        s = min(cands, key=lambda r: (sizes[r], r))
        nbrs = [(k[1], c) for k, c in conn.items() if k[0] == s]
        t = min(nbrs, key=lambda tc: (-tc[1], -sizes[tc[0]], tc[0]))[0]
        cur[cur == s] = t
    return renumber_by_first_ref(cur)



# ---------------------------------------------------------------- cluster


def cluster_superpoints_ref(
    edges,
    features,
    weights=None,
    n_superpoints=None,
    regularization=None,
    edge_weights=None,
    size_exponent=0.0,
    boundary_weight=0.0,
    boundary_exponent=0.0,
):
    """Brute-force greedy agglomeration with the documented key of ops.cluster_superpoints:
    every step rescans all adjacent region pairs and merges the one of smallest
    (key, min id, max id); the merged region keeps the smaller id. O(N E) - tiny graphs only.
    Arithmetic follows the kernel's order so float64 results match exactly."""
    feats = np.asarray(features, dtype=np.float64)
    n = len(feats)
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    ew = np.ones(len(e)) if edge_weights is None else np.asarray(edge_weights, dtype=np.float64)
    target = n_superpoints or 1
    reg = np.inf if regularization is None else regularization
    total = 0.0
    for v in w.tolist():
        total += v
    w_ref = total / max(1.0, float(n_superpoints or n))
    mean = {i: feats[i].tolist() for i in range(n)}
    mass = {i: float(w[i]) for i in range(n)}
    lab = np.arange(n)
    regions = n
    while regions > target:
        shared: dict[tuple[int, int], float] = {}
        for (u, v), x in zip(e.tolist(), ew.tolist()):
            a, b = int(lab[u]), int(lab[v])
            if a == b:
                continue
            key = (min(a, b), max(a, b))
            shared[key] = shared.get(key, 0.0) + x
        best = None
        for (a, b), s in shared.items():
            d2 = 0.0
            for x, y in zip(mean[a], mean[b]):
                d2 += (x - y) * (x - y)
            wa, wb = mass[a], mass[b]
            ws = wa + wb
            k = wa * wb / ws * d2
            if size_exponent != 0.0:
                k *= (ws / w_ref) ** size_exponent
            if boundary_exponent != 0.0:
                k /= max(s, 1e-12) ** boundary_exponent
            if boundary_weight != 0.0:
                k -= boundary_weight * s
            if best is None or (k, a, b) < best:
                best = (k, a, b)
        if best is None or best[0] > reg:
            break
        _, a, b = best
        wa, wb = mass[a], mass[b]
        ws = wa + wb
        mean[a] = [(wa * x + wb * y) / ws for x, y in zip(mean[a], mean[b])]
        mass[a] = ws
        del mean[b], mass[b]
        lab[lab == b] = a
        regions -= 1
    return renumber_by_first_ref(lab)


def cluster_grid_edges_ref(h: int, w: int, mask=None):
    """4-connected grid edges between masked pixels, in node ids of the masked pixels
    (raster order), plus the pixel -> node map."""
    m = np.ones((h, w), bool) if mask is None else np.asarray(mask, bool)
    node = np.full(h * w, -1, np.int64)
    node[m.reshape(-1)] = np.arange(int(m.sum()))
    idx = node.reshape(h, w)
    pairs = [
        np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
        np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1),
    ]
    e = np.concatenate(pairs)
    e = e[(e >= 0).all(1)]
    return e, node


def is_connected_partition(edges, sp) -> bool:
    """Every superpoint induces a connected subgraph (scipy connected_components)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(sp)
    if n == 0:
        return True
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    e = e[sp[e[:, 0]] == sp[e[:, 1]]]
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    k, comp = connected_components(g, directed=False)
    return k == len(np.unique(sp))



# ---------------------------------------------------------------- serialize


def morton_ref(x: int, y: int, z: int, depth: int) -> int:
    """Bit-loop Morton code: bit b of x, y, z -> bits 3b+2, 3b+1, 3b."""
    code = 0
    for b in range(depth):
        code |= ((x >> b) & 1) << (3 * b + 2)
        code |= ((y >> b) & 1) << (3 * b + 1)
        code |= ((z >> b) & 1) << (3 * b)
    return code


def hilbert_ref(x: int, y: int, z: int, depth: int) -> int:
    """Skilling's AxesToTranspose in plain Python, then the transpose bits read out MSB first."""
    X = [x, y, z]
    m = 1 << (depth - 1)
    q = m
    while q > 1:
        p = q - 1
        for i in range(3):
            if X[i] & q:
                X[0] ^= p
            else:
                t = (X[0] ^ X[i]) & p
                X[0] ^= t
                X[i] ^= t
        q >>= 1
    for i in range(1, 3):
        X[i] ^= X[i - 1]
    t = 0
    q = m
    while q > 1:
        if X[2] & q:
            t ^= q - 1
        q >>= 1
    X = [v ^ t for v in X]
    code = 0
    for b in range(depth - 1, -1, -1):
        for i in range(3):
            code = (code << 1) | ((X[i] >> b) & 1)
    return code


def serialize_ref(coords, order: str, depth: int, batch=None) -> np.ndarray:
    c = np.asarray(coords, dtype=np.int64)
    if order.endswith("-trans"):
        c = c[:, [1, 0, 2]]
    fn = hilbert_ref if order.startswith("hilbert") else morton_ref
    out = np.array([fn(int(a), int(b), int(d), depth) for a, b, d in c], dtype=np.int64).reshape(-1)
    if batch is not None:
        out = out | (np.asarray(batch, dtype=np.int64) << (3 * depth))
    return out


# ---------------------------------------------------------------- sparse


def kernel_map_ref(coords, batch=None, kernel_size=3, dilation=1) -> np.ndarray:
    """Dict of (batch, x, y, z) -> first row; lexicographic (dx, dy, dz) offsets."""
    c = np.asarray(coords, dtype=np.int64).reshape(-1, 3)
    b = np.zeros(len(c), np.int64) if batch is None else np.asarray(batch, dtype=np.int64)
    table: dict = {}
    for i in range(len(c)):
        table.setdefault((int(b[i]), *map(int, c[i])), i)
    r = kernel_size // 2
    offs = [(dx * dilation, dy * dilation, dz * dilation)
            for dx in range(-r, r + 1) for dy in range(-r, r + 1) for dz in range(-r, r + 1)]
    out = np.full((len(c), len(offs)), -1, dtype=np.int64)
    for i in range(len(c)):
        x, y, z = map(int, c[i])
        for k, (dx, dy, dz) in enumerate(offs):
            out[i, k] = table.get((int(b[i]), x + dx, y + dy, z + dz), -1)
    return out


def downsample_map_ref(coords, stride=2, batch=None):
    """np.floor_divide + np.unique over (batch, x, y, z) rows."""
    c = np.floor_divide(np.asarray(coords, dtype=np.int64).reshape(-1, 3), stride)
    b = np.zeros(len(c), np.int64) if batch is None else np.asarray(batch, dtype=np.int64)
    rows = np.concatenate([b[:, None], c], axis=1)
    uniq, inverse = np.unique(rows, axis=0, return_inverse=True)
    return inverse.reshape(-1), uniq[:, 1:], uniq[:, 0]


# ---------------------------------------------------------------- features


def geometric_features_ref(xyz, neighbors):
    """np.linalg.eigh on each neighbourhood's population covariance (point + valid
    neighbours, entries -1 or equal to the point skipped), SPG definitions.
    Returns dict of float64 arrays: linearity, planarity, scattering, verticality,
    normals (n_z >= 0), eigenvalues (descending)."""
    x = np.asarray(xyz, dtype=np.float64)
    nb = np.asarray(neighbors)
    n = len(x)
    out = {
        "linearity": np.zeros(n),
        "planarity": np.zeros(n),
        "scattering": np.ones(n),
        "verticality": np.zeros(n),
        "normals": np.tile([0.0, 0.0, 1.0], (n, 1)),
        "eigenvalues": np.zeros((n, 3)),
    }
    for i in range(n):
        ids = [i] + [int(j) for j in nb[i] if j >= 0 and j != i]
        d = x[ids] - x[i]
        d = d - d.mean(axis=0)
        cov = d.T @ d / len(ids)
        if not np.abs(cov).max() > 0:
            continue
        w, v = np.linalg.eigh(cov)
        lam = np.maximum(w[::-1], 0.0)
        vec = v[:, ::-1]
        out["eigenvalues"][i] = lam
        if lam[0] <= 0:
            continue
        s = np.sqrt(lam)
        out["linearity"][i] = (s[0] - s[1]) / s[0]
        out["planarity"][i] = (s[1] - s[2]) / s[0]
        out["scattering"][i] = s[2] / s[0]
        u = (np.abs(vec) * lam[None, :]).sum(axis=1)
        out["verticality"][i] = abs(u[2]) / np.linalg.norm(u)
        nrm = vec[:, 2] / np.linalg.norm(vec[:, 2])
        if nrm[2] < 0 or (nrm[2] == 0 and (nrm[1] < 0 or (nrm[1] == 0 and nrm[0] < 0))):
            nrm = -nrm
        out["normals"][i] = nrm
    return out


# ---------------------------------------------------------------- metrics


def boundary_metrics_ref(labels, superpoints, edges, tolerance=1):
    """Explicit Python sets. Returns (gt, gt_recalled, pred, pred_correct)."""
    lab = [int(v) for v in labels]
    sp = [int(v) for v in superpoints]
    E = [(int(a), int(b)) for a, b in np.asarray(edges).reshape(-1, 2)]
    valid = [k for k, (a, b) in enumerate(E) if lab[a] >= 0 and lab[b] >= 0]
    gt = {k for k in valid if lab[E[k][0]] != lab[E[k][1]]}
    pred = {k for k in valid if sp[E[k][0]] != sp[E[k][1]]}

    def dilate(T):
        if tolerance == 0:
            return set(T)
        nodes = {v for k in T for v in E[k]}
        for _ in range(tolerance - 1):
            grown = set(nodes)
            for k in valid:
                a, b = E[k]
                if a in nodes or b in nodes:
                    grown.update((a, b))
            nodes = grown
        return {k for k in valid if E[k][0] in nodes or E[k][1] in nodes}

    return len(gt), len(gt & dilate(pred)), len(pred), len(pred & dilate(gt))


def oracle_accuracy_ref(labels, superpoints):
    """Majority label per superpoint with collections.Counter. Returns (correct, total, n_sp)."""
    from collections import Counter, defaultdict

    groups = defaultdict(list)
    for lab, sp in zip(np.asarray(labels).tolist(), np.asarray(superpoints).tolist()):
        groups[sp].append(lab)
    correct = total = 0
    for members in groups.values():
        c = Counter(lab for lab in members if lab >= 0)
        if c:
            best = max(c.items(), key=lambda kv: (kv[1], -kv[0]))[0]
            correct += c[best]
            total += sum(c.values())
    return correct, total, len(groups)


# ------------------------------------------------- LAZ extra-byte layers (ops.laz)
class _FastAcModel:
    """LASzip's adaptive 256-symbol ArithmeticModel (encoder side), written out plainly."""

    def __init__(self):
        self.count = [1] * 256
        self.dist = [0] * 256
        self.total = 0
        self.cycle = 256
        self.update()
        self.cycle = self.until = (256 + 6) >> 1

    def update(self):
        self.total += self.cycle
        if self.total > 1 << 15:
            self.total = 0
            for k in range(256):
                self.count[k] = (self.count[k] + 1) >> 1
                self.total += self.count[k]
        scale = 0x80000000 // self.total
        s = 0
        for k in range(256):
            self.dist[k] = (scale * s) >> 16
            s += self.count[k]
        self.cycle = min((5 * self.cycle) >> 2, (256 + 6) << 3)
        self.until = self.cycle


def _fastac_encode(symbols_and_models) -> bytes:
    """Said's FastAC encoder as LASzip runs it (32-bit base and length, carry into the
    bytes already written, the 2-3 zero bytes of ``done``)."""
    out = bytearray()
    base, length = 0, 0xFFFFFFFF

    def carry():
        i = len(out) - 1
        while i >= 0 and out[i] == 0xFF:
            out[i] = 0
            i -= 1
        if i >= 0:
            out[i] += 1

    def renorm():
        nonlocal base, length
        while True:
            out.append(base >> 24)
            base = (base << 8) & 0xFFFFFFFF
            length = (length << 8) & 0xFFFFFFFF
            if length >= 1 << 24:
                break

    for sym, m in symbols_and_models:
        init = base
        if sym == 255:
            x = m.dist[sym] * (length >> 15)
            base = (base + x) & 0xFFFFFFFF
            length -= x
        else:
            length >>= 15
            x = m.dist[sym] * length
            base = (base + x) & 0xFFFFFFFF
            length = m.dist[sym + 1] * length - x
        if init > base:
            carry()
        if length < 1 << 24:
            renorm()
        m.count[sym] += 1
        m.until -= 1
        if m.until == 0:
            m.update()
    init = base
    another = length > 2 * (1 << 24)
    if another:
        base = (base + (1 << 24)) & 0xFFFFFFFF
        length = 1 << 23
    else:
        base = (base + (1 << 23)) & 0xFFFFFFFF
        length = 1 << 15
    if init > base:
        carry()
    renorm()
    out += b"\0\0\0" if another else b"\0\0"
    return bytes(out)


def laz_byte_layer_ref(values, contexts=None) -> bytes:
    """One LASzip BYTE14 v3 layer of the byte column ``values`` of one chunk: differences to
    the last byte of the point's context (a fresh model and the previous context's last byte
    on a first switch to a context; on a switch back, the previous context's last byte, as
    LASzip v3 does), b"" when the byte never changes."""
    v = [int(x) for x in values]
    ctx = [0] * len(v) if contexts is None else [int(c) for c in contexts]
    if all(x == v[0] for x in v):
        return b""
    models, last = {ctx[0]: _FastAcModel()}, {ctx[0]: v[0]}
    cur = ctx[0]
    coded = []
    for p in range(1, len(v)):
        c = ctx[p]
        key = cur
        if c != cur:
            cur = c
            if c not in models:
                models[c] = _FastAcModel()
                last[c] = last[key]
                key = c
        coded.append(((v[p] - last[key]) % 256, models[c]))
        last[key] = v[p]
    return _fastac_encode(coded)
