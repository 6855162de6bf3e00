"""Rotations as unit quaternions, and the polar decomposition of 3x3 matrices.

The paper (section 3.2.2, following Shoemake & Duff [20]) blends deformation
gradients by splitting each into a rotation and a symmetric stretch, D = R S,
interpolating R as a quaternion by SLERP and S linearly. This module holds the
pieces of that: the batched polar decomposition, quaternion <-> matrix
conversion, SLERP, and axis-angle rotations for pose edits (section 3.2.4).

Quaternions are ``(..., 4)`` float arrays ordered w, x, y, z (scalar first).

Reflections. A gradient with det D < 0 (an inverted triangle) has no
decomposition D = R S with R a proper rotation and S positive definite. The
convention here keeps R a proper rotation, the one nearest D (maximizing
tr(R^T D)), and lets S absorb the reflection: with D = U diag(s) V^T,

    R = U diag(1, 1, det(U V^T)) V^T,   S = R^T D = V diag(s1, s2, +-s3) V^T,

so S is symmetric with a negative eigenvalue along the direction that was
flipped, and R S = D holds to round-off. An inverted face then blends
through a flattened one rather than through a half turn.

Algorithm. For well-conditioned matrices with det D > 0, Higham's scaled
Newton iteration X <- (g X + X^-T / g) / 2 converges to the orthogonal polar
factor in about six steps; the inverse is the cofactor matrix over the
determinant, so every step is a handful of elementwise operations. Inverted,
(near-)singular or non-converging matrices go through the SVD instead.
"""

from __future__ import annotations

import numpy as np

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.parallel import threaded_blocks

# Below this, det D / |D|_F^3 is too close to singular (or negative) for the
# Newton iteration; such matrices are decomposed by the SVD.
_NEWTON_MIN_RELATIVE_DET = 1e-9
# Newton steps stop once no matrix in a block moves by more than this
# (Frobenius norm; the limit has norm sqrt(3)).
_NEWTON_TOLERANCE = 1e-13
_NEWTON_MAX_STEPS = 40
# Matrices iterated together: small enough that every temporary of a step
# stays in cache, which halves the time against one pass over all matrices.
_NEWTON_BLOCK = 4096
# Matrices decomposed together by :func:`polar_decomposition`, bounding the
# memory of its temporaries.
_POLAR_CHUNK = 1 << 16
# Quaternions converted to matrices at a time.
_CACHED_QUATERNIONS = 8192
# Below this angle (radians, between the two rotations on the 3-sphere) SLERP
# falls back to normalized linear interpolation, which agrees to O(angle^3).
_SLERP_MIN_ANGLE = 1e-6


def matrices_from_quaternions(quaternions: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions.

    Parameters
    ----------
    quaternions : (..., 4) float array, w-x-y-z, nonzero (need not be unit:
        the matrix is that of the normalized quaternion)

    Returns
    -------
    (..., 3, 3) float array, proper rotations.
    """
    q = np.asarray(quaternions, dtype=np.float64)
    if q.size <= 4 * _CACHED_QUATERNIONS:
        return _matrices_in_cache(q)
    # Block by block, so that the dozen temporaries stay in the processor's cache:
    # 30,000 quaternions (a pose edit's part) 2.4 ms at once, 1.0 ms so.
    flat = q.reshape(-1, 4)
    matrices = np.empty((len(flat), 3, 3))
    for start in range(0, len(flat), _CACHED_QUATERNIONS):
        block = slice(start, start + _CACHED_QUATERNIONS)
        matrices[block] = _matrices_in_cache(flat[block])
    return matrices.reshape(q.shape[:-1] + (3, 3))


def _matrices_in_cache(q: np.ndarray) -> np.ndarray:
    """:func:`matrices_from_quaternions` of a few quaternions, (..., 4) float64."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    entries = rotation_entries(w, x, y, z, 2.0 / np.einsum("...i,...i->...", q, q))
    matrices = np.empty(q.shape[:-1] + (3, 3))
    for i, row in enumerate(entries):
        for j, entry in enumerate(row):
            matrices[..., i, j] = entry
    return matrices


def rotation_entries(w: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
                     s: np.ndarray | float) -> list[list[np.ndarray]]:
    """The nine entries of the rotation matrices of quaternions given by their components.

    For kernels that work on components (structure of arrays) rather than on
    (..., 3, 3) stacks.

    Parameters
    ----------
    w, x, y, z : (...) float arrays, the quaternions' components
    s : (...) float array or float, 2 / |q|^2 (2 for unit quaternions)

    Returns
    -------
    rows of (...) float arrays: ``entries[i][j]`` is entry (i, j) of every matrix
    """
    xs, ys, zs = x * s, y * s, z * s
    wx, wy, wz = w * xs, w * ys, w * zs
    xx, xy, xz = x * xs, x * ys, x * zs
    yy, yz, zz = y * ys, y * zs, z * zs
    return [[1.0 - (yy + zz), xy - wz, xz + wy],
            [xy + wz, 1.0 - (xx + zz), yz - wx],
            [xz - wy, yz + wx, 1.0 - (xx + yy)]]


def quaternions_from_matrices(rotations: np.ndarray) -> np.ndarray:
    """Unit quaternions of rotation matrices, with w >= 0.

    Shepperd's method: the symmetric 4x4 matrix K below equals 4 q q^T, so
    its column with the largest diagonal entry is q times the largest, hence
    best conditioned, component.

    Parameters
    ----------
    rotations : (..., 3, 3) float array, proper rotations

    Returns
    -------
    (..., 4) float array, w-x-y-z, unit norm, w >= 0.
    """
    r = np.asarray(rotations, dtype=np.float64)
    r00, r01, r02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    r10, r11, r12 = r[..., 1, 0], r[..., 1, 1], r[..., 1, 2]
    r20, r21, r22 = r[..., 2, 0], r[..., 2, 1], r[..., 2, 2]
    k = np.stack(
        [
            np.stack([1.0 + r00 + r11 + r22, r21 - r12, r02 - r20, r10 - r01], axis=-1),
            np.stack([r21 - r12, 1.0 + r00 - r11 - r22, r01 + r10, r02 + r20], axis=-1),
            np.stack([r02 - r20, r01 + r10, 1.0 - r00 + r11 - r22, r12 + r21], axis=-1),
            np.stack([r10 - r01, r02 + r20, r12 + r21, 1.0 - r00 - r11 + r22], axis=-1),
        ],
        axis=-1,
    )
    best = np.argmax(np.diagonal(k, axis1=-2, axis2=-1), axis=-1)
    q = np.take_along_axis(k, best[..., None, None], axis=-1)[..., 0]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def axis_angle_quaternions(axes: np.ndarray, angles: np.ndarray | float) -> np.ndarray:
    """Quaternions of rotations by ``angles`` about ``axes`` (right-hand rule).

    Parameters
    ----------
    axes : (..., 3) float array, nonzero, need not be unit
    angles : (...) float array or float, radians

    Returns
    -------
    (..., 4) float array, w-x-y-z, unit norm.

    Raises
    ------
    InvalidInput
        an axis of zero length.
    """
    axes = np.asarray(axes, dtype=np.float64)
    length = np.linalg.norm(axes, axis=-1, keepdims=True)
    if not np.all(length > 0):
        raise InvalidInput("rotation axis has zero length; give a nonzero 3-vector")
    half = 0.5 * np.asarray(angles, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axes / length], axis=-1)


def slerp(start: np.ndarray, end: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation of rotations, along the shorter arc.

    q and -q are the same rotation; ``end`` is negated where it lies in the
    other hemisphere from ``start``, so the interpolation never turns the long
    way round. The angle is taken as 2 atan2(|a - b|, |a + b|), which stays
    accurate for nearly equal rotations where arccos of the dot product does
    not; below a tiny angle the weights become the linear ones.

    Parameters
    ----------
    start : (..., 4) float array, unit quaternions at t = 0
    end : (..., 4) float array, unit quaternions at t = 1
    t : (...) float array or float, interpolation parameter, broadcast
        against the quaternions' leading dimensions

    Returns
    -------
    (..., 4) float array, unit quaternions.
    """
    start = np.asarray(start, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    flip = np.einsum("...i,...i->...", start, end)[..., None] < 0
    end = np.where(flip, -end, end)
    difference, total = end - start, end + start
    half_angle = np.arctan2(
        np.sqrt(np.einsum("...i,...i->...", difference, difference)),
        np.sqrt(np.einsum("...i,...i->...", total, total)),
    )[..., None]
    angle = 2.0 * half_angle
    small = angle < _SLERP_MIN_ANGLE
    sin_angle = np.where(small, 1.0, np.sin(angle))
    weight_start = np.where(small, 1.0 - t, np.sin((1.0 - t) * angle) / sin_angle)
    weight_end = np.where(small, t, np.sin(t * angle) / sin_angle)
    q = weight_start * start + weight_end * end
    return q / np.sqrt(np.einsum("...i,...i->...", q, q))[..., None]


def _cofactors(x: np.ndarray) -> np.ndarray:
    """Cofactor matrices, component-major: x and the result are (3, 3, N).

    Column j of the cofactor matrix is x_{j+1} x x_{j+2} (columns of x), so
    that X^-T = cofactors(X) / det(X).
    """
    a = x[:, [1, 2, 0]]
    b = x[:, [2, 0, 1]]
    return a[[1, 2, 0]] * b[[2, 0, 1]] - a[[2, 0, 1]] * b[[1, 2, 0]]


def _newton_orthogonal_factors(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthogonal polar factors of well-conditioned matrices, component-major.

    Parameters
    ----------
    x : (3, 3, N) float array, x[i, j] is entry (i, j) of every matrix

    Returns
    -------
    factors : (3, 3, N) float array
    converged : (N,) bool array
    """
    for _ in range(_NEWTON_MAX_STEPS):
        cof = _cofactors(x)
        det = np.einsum("im,im->m", x[:, 0], cof[:, 0])
        # Frobenius-norm scaling g = sqrt(|X^-1| / |X|) (Higham 1986).
        g = np.sqrt(
            np.sqrt(np.einsum("ijm,ijm->m", cof, cof) / np.einsum("ijm,ijm->m", x, x))
            / np.abs(det)
        )
        step = (0.5 * g) * x + cof * (0.5 / (g * det))
        change = step - x
        moved = np.einsum("ijm,ijm->m", change, change)
        x = step
        if moved.max(initial=0.0) <= _NEWTON_TOLERANCE**2:
            break
    return x, moved <= _NEWTON_TOLERANCE**2


def _nearest_rotations_svd(matrices: np.ndarray) -> np.ndarray:
    """Proper rotations nearest to arbitrary matrices, by the SVD.

    Parameters
    ----------
    matrices : (N, 3, 3) float array

    Returns
    -------
    (N, 3, 3) float array, U diag(1, 1, det(U V^T)) V^T.
    """
    u, _, vt = np.linalg.svd(matrices)
    u[..., :, 2] *= np.sign(np.linalg.det(u @ vt))[..., None]
    return u @ vt


def nearest_rotations(matrices: np.ndarray) -> np.ndarray:
    """The proper rotation nearest (in Frobenius norm) to every 3x3 matrix.

    For det > 0 this is the orthogonal polar factor; for det < 0 the
    reflection is moved into the stretch (see the module docstring).

    Parameters
    ----------
    matrices : (..., 3, 3) float array

    Returns
    -------
    (..., 3, 3) float array, orthogonal with determinant +1.
    """
    matrices = np.asarray(matrices, dtype=np.float64)
    flat = matrices.reshape(-1, 3, 3)
    norm = np.linalg.norm(flat, axis=(1, 2))
    det = np.einsum("mi,mi->m", flat[:, :, 0], np.cross(flat[:, :, 1], flat[:, :, 2]))
    newton = det > _NEWTON_MIN_RELATIVE_DET * norm**3
    rotations = np.empty_like(flat)
    ids = np.flatnonzero(newton)
    component_major = np.ascontiguousarray(np.moveaxis(flat[ids], 0, -1))
    for start in range(0, len(ids), _NEWTON_BLOCK):
        block = slice(start, start + _NEWTON_BLOCK)
        factors, converged = _newton_orthogonal_factors(component_major[..., block])
        rotations[ids[block]] = np.moveaxis(factors, -1, 0)
        newton[ids[block][~converged]] = False
    svd = np.flatnonzero(~newton)
    rotations[svd] = _nearest_rotations_svd(flat[svd])
    return rotations.reshape(matrices.shape)


def polar_rotations(matrices: np.ndarray) -> np.ndarray:
    """The rotations R of the polar decompositions D = R S, as quaternions.

    Parameters
    ----------
    matrices : (..., 3, 3) float array, D

    Returns
    -------
    (..., 4) float array, unit quaternions w-x-y-z, w >= 0
    """
    matrices = np.asarray(matrices, dtype=np.float64)
    flat = matrices.reshape(-1, 3, 3)
    rotations = np.empty((len(flat), 4))

    # In chunks, on every core: the conversions' temporaries for all frames of a
    # large mesh at once would take gigabytes and run several times slower.
    def rotate(chunk: slice) -> None:
        rotations[chunk] = quaternions_from_matrices(nearest_rotations(flat[chunk]))

    threaded_blocks(rotate, len(flat), _POLAR_CHUNK)
    return rotations.reshape(matrices.shape[:-2] + (4,))


def polar_stretches(matrices: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """The stretches S = R^T D of polar decompositions whose rotations are known.

    S comes from the rotation the quaternion actually encodes, so that R S = D
    holds up to the (round-off) asymmetry removed here.

    Parameters
    ----------
    matrices : (..., 3, 3) float array, D
    rotations : (..., 4) float array, R as unit quaternions

    Returns
    -------
    (..., 3, 3) float array, symmetric
    """
    stretches = np.swapaxes(matrices_from_quaternions(rotations), -1, -2) @ matrices
    return 0.5 * (stretches + np.swapaxes(stretches, -1, -2))


def polar_decomposition(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Polar decomposition D = R S of 3x3 matrices, R a proper rotation.

    Parameters
    ----------
    matrices : (..., 3, 3) float array, D

    Returns
    -------
    rotations : (..., 4) float array, R as unit quaternions w-x-y-z, w >= 0
    stretches : (..., 3, 3) float array, S symmetric; positive semi-definite
        where det D >= 0, one negative eigenvalue where det D < 0 (see the
        module docstring). ``matrices_from_quaternions(rotations) @ stretches``
        equals D to round-off.
    """
    rotations = polar_rotations(matrices)
    return rotations, polar_stretches(np.asarray(matrices, dtype=np.float64), rotations)
