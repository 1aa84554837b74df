"""Rotation conversions (batched, differentiable).

6D layout follows Zhou et al. 2019 as in PyTorch3D: the first two *rows* of the
rotation matrix, `x = [R[0, :], R[1, :]]`.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def rot6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt."""
    a1, a2 = x[..., :3], x[..., 3:6]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-2)


def matrix_to_rot6d(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6)."""
    return R[..., :2, :].reshape(*R.shape[:-2], 6)


def axis_angle_to_matrix(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors -> (..., 3, 3) (Rodrigues; smooth at 0)."""
    angle2 = (v * v).sum(-1, keepdim=True)
    angle = torch.sqrt(angle2 + 1e-12)
    # Taylor-safe coefficients
    small = angle2 < 1e-8
    s = torch.where(small, 1 - angle2 / 6, torch.sin(angle) / angle)
    c = torch.where(small, 0.5 - angle2 / 24, (1 - torch.cos(angle)) / (angle2 + 1e-30))
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    K = torch.stack((zero, -z, y, z, zero, -x, -y, x, zero), -1).reshape(*v.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=v.dtype, device=v.device).expand(K.shape)
    return eye + s[..., None] * K + c[..., None] * (K @ K)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) via quaternions (robust near pi)."""
    import roma

    return roma.rotmat_to_rotvec(R)


def yaw_matrix(yaw: torch.Tensor) -> torch.Tensor:
    """(...,) angle about +z -> (..., 3, 3)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    o, z = torch.ones_like(yaw), torch.zeros_like(yaw)
    return torch.stack((c, -s, z, s, c, z, z, z, o), -1).reshape(*yaw.shape, 3, 3)


def _horn_matrix(m: torch.Tensor) -> torch.Tensor:
    """(9, N) row-major 3x3 matrices M, batch last -> Horn's symmetric K (16, N), batch last,
    with q^T K q = trace(R(q)^T M)."""
    # Horn's S_ab (x_a y_b summed) is M[b, a]: the names below are S's
    xx, yx, zx, xy, yy, zy, xz, yz, zz = m.unbind(0)
    return torch.stack((xx + yy + zz, yz - zy, zx - xz, xy - yx,
                        yz - zy, xx - yy - zz, xy + yx, zx + xz,
                        zx - xz, xy + yx, yy - xx - zz, yz + zy,
                        xy - yx, zx + xz, yz + zy, zz - xx - yy))


def _top_eigenvector_4x4(K: torch.Tensor, max_iters: int = 60) -> tuple[torch.Tensor, torch.Tensor]:
    """Largest eigenpair of traceless symmetric 4x4 matrices K (16, N), batch last, without a
    LAPACK call per matrix (Theobald's QCP): Newton on the characteristic quartic from an upper
    bound (monotone, as all roots are real), then a row of adj(K - lambda I) = mu v v^T.
    Returns the eigenvector (4, N), unnormalized and ~0 where the top eigenvalue is repeated,
    and the eigenvalue (N,)."""
    c0 = _rowsum(K[:4] * _cofactors_4x4(K, rows=1))  # det K, along the first row
    c1 = -_rowsum(_cofactors_4x4(K, diagonal=True))  # minus the 3x3 principal minors' sum
    fro2 = _rowsum(K * K)
    c2 = -0.5 * fro2  # the 2x2 principal minors' sum, for a traceless symmetric matrix
    lam = torch.sqrt(0.75 * fro2)  # sqrt(3) |M|_F >= sigma_1 + sigma_2 + sigma_3 >= every eigenvalue
    for it in range(max_iters):
        lam2 = lam * lam
        p = (lam2 + c2) * lam2 + c1 * lam + c0
        dp = (4 * lam2 + 2 * c2) * lam + c1
        step = p / dp.clamp_min(1e-300)
        lam = lam - step
        if it % 4 == 3 and bool((step.abs() <= 1e-13 * fro2.sqrt()).all()):
            break
    A = K.clone()
    A[_DIAGONAL.to(K.device)] -= lam
    A = _cofactors_4x4(A).view(4, 4, -1)  # symmetric adjugate
    v, best = A[0], _rowsum(A[0] * A[0])  # keep its row of largest norm
    for row in A[1:]:
        n = _rowsum(row * row)
        v, best = torch.where(n > best, row, v), torch.maximum(n, best)
    return v, lam


def _rowsum(x: torch.Tensor) -> torch.Tensor:
    """(k, N) -> (N,) by k - 1 adds (a reduction over the strided first dim is ~10x slower)."""
    out = x[0].clone()
    for r in x[1:]:
        out += r
    return out


_MINOR_ROWS = torch.tensor([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])
# (9 * 16,) flat indices of a 4x4: entry (k, l) of the 3x3 minor (i, j), in (k, l, i, j) order
_MINOR_INDEX = torch.stack([4 * _MINOR_ROWS[:, k][:, None] + _MINOR_ROWS[:, l][None, :]
                            for k in range(3) for l in range(3)]).flatten()
_COFACTOR_SIGN = torch.tensor([1.0, -1, 1, -1, -1, 1, -1, 1, 1, -1, 1, -1, -1, 1, -1, 1])[:, None]
_DIAGONAL = torch.tensor([0, 5, 10, 15])


def _cofactors_4x4(A: torch.Tensor, rows: int = 4, diagonal: bool = False) -> torch.Tensor:
    """(16, N) 4x4 matrices, batch last -> the cofactors (16, N) (the first `rows` rows only,
    (4 * rows, N), or the 4 diagonal ones, (4, N))."""
    pick = _DIAGONAL if diagonal else torch.arange(4 * rows)
    idx = _MINOR_INDEX.view(9, 16)[:, pick]
    a, b, c, d, e, f, g, h, i = A[idx.flatten().to(A.device)].view(9, len(pick), -1).unbind(0)
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return det * _COFACTOR_SIGN[pick].to(A)


def _quaternion_soa_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(4, N) unit quaternions (w, x, y, z), batch last -> (9, N) row-major rotations."""
    w, x, y, z = q.unbind(0)
    return torch.stack((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def _skew(u: torch.Tensor) -> torch.Tensor:
    x, y, z = u.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack((o, -z, y, z, o, -x, -y, x, o), -1).reshape(*u.shape[:-1], 3, 3)


def _vee_antisym(X: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> vee(X - X^T) (..., 3), so that <X, skew(w)> = w . vee_antisym(X)."""
    return torch.stack((X[..., 2, 1] - X[..., 1, 2], X[..., 0, 2] - X[..., 2, 0], X[..., 1, 0] - X[..., 0, 1]), -1)


class _SpecialProcrustes(torch.autograd.Function):
    @staticmethod
    def forward(ctx, M: torch.Tensor, gradient_eps: float) -> torch.Tensor:
        # (9, N), float64 (float32 loses 1e-3 where two singular values nearly meet): contiguous rows
        m = M.detach().reshape(-1, 9).T.double().contiguous()
        v, _ = _top_eigenvector_4x4(_horn_matrix(m))
        n = _rowsum(v * v).sqrt()
        r = _quaternion_soa_to_matrix(v / n.clamp_min(1e-300))
        R = r.T.reshape(M.shape)
        bad = (n <= 1e-9 * _rowsum(m * m) ** 1.5) | ~torch.isfinite(r).all(0)
        if bool(bad.any()):  # a repeated top eigenvalue: no closed-form eigenvector, use the SVD
            R.view(-1, 3, 3)[bad] = _svd_special_procrustes(M.detach().reshape(-1, 3, 3)[bad].double())
        R = R.to(M.dtype)
        ctx.save_for_backward(M, R)
        ctx.eps = gradient_eps
        return R

    @staticmethod
    def backward(ctx, G: torch.Tensor):
        # dR = R [w]x with (tr(S) I - S) w = vee(R^T dM - dM^T R), S = R^T M symmetric; so
        # dL/dM = R [u]x with u = H^-1 vee(R^T G - G^T R), H = tr(S) I - S, damped like roma's
        # (H^2 + eps^2)^-1 H where it is singular. Elementwise, batch last: no 3x3 solve per matrix.
        M, R = ctx.saved_tensors
        Rt = R.transpose(-1, -2)
        S = Rt @ M
        g = _vee_antisym(Rt @ G).reshape(-1, 3).T  # (3, N)
        s = S.reshape(-1, 9).T  # (9, N)
        tr = s[0] + s[4] + s[8]
        # H's six entries (symmetrized S)
        h00, h11, h22 = tr - s[0], tr - s[4], tr - s[8]
        h01, h02, h12 = -0.5 * (s[1] + s[3]), -0.5 * (s[2] + s[6]), -0.5 * (s[5] + s[7])
        e2 = ctx.eps ** 2
        a00 = h00 * h00 + h01 * h01 + h02 * h02 + e2
        a11 = h01 * h01 + h11 * h11 + h12 * h12 + e2
        a22 = h02 * h02 + h12 * h12 + h22 * h22 + e2
        a01 = h00 * h01 + h01 * h11 + h02 * h12
        a02 = h00 * h02 + h01 * h12 + h02 * h22
        a12 = h01 * h02 + h11 * h12 + h12 * h22
        b0 = h00 * g[0] + h01 * g[1] + h02 * g[2]
        b1 = h01 * g[0] + h11 * g[1] + h12 * g[2]
        b2 = h02 * g[0] + h12 * g[1] + h22 * g[2]
        c00, c11, c22 = a11 * a22 - a12 * a12, a00 * a22 - a02 * a02, a00 * a11 - a01 * a01
        c01, c02, c12 = a02 * a12 - a01 * a22, a01 * a12 - a02 * a11, a01 * a02 - a00 * a12
        det = a00 * c00 + a01 * c01 + a02 * c02  # A is positive definite: det >= eps^6
        u = torch.stack((c00 * b0 + c01 * b1 + c02 * b2, c01 * b0 + c11 * b1 + c12 * b2,
                         c02 * b0 + c12 * b1 + c22 * b2)) / det
        return R @ _skew(u.T.reshape(*M.shape[:-2], 3)), None


def _svd_special_procrustes(M: torch.Tensor) -> torch.Tensor:
    U, _, Vh = torch.linalg.svd(M)
    d = torch.det(U @ Vh)
    U = torch.cat([U[..., :2], U[..., 2:] * d[..., None, None]], -1)
    return U @ Vh


def special_procrustes(M: torch.Tensor, gradient_eps: float = 1e-5) -> torch.Tensor:
    """(..., 3, 3) -> the rotation R maximizing trace(R^T M) (det +1), differentiable.

    Horn's quaternion form solved in closed form per matrix (elementwise float64, no LAPACK call
    per matrix: ~10x faster than roma's on CPU for Anny's 104 bones x 64 bodies), with the
    polar-decomposition derivative in backward (damped like roma's where the solution is ambiguous)."""
    return _SpecialProcrustes.apply(M, gradient_eps)
