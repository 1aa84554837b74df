"""Pose priors and joint limits for Anny's default rig: body pose GMM, hand joint limits, hand synergies.

Body (`BodyPosePrior`): a Gaussian mixture over the 105 body_pose axis-angle numbers
(35 bones x 3, `BODY_BONES`), fitted by EM to the retargeted CMU + HDM05 frames and their
left/right mirrors (as SMPLify's GMM on CMU poses). `.nll(body_pose (B, 35, 3)) -> (B,)`
is the negative log density (differentiable; lower = more natural).
`joint_limit_loss(body_pose) -> (B,)`: squared excess outside per-bone, per-component
boxes measured from the same frames (0.5 / 99.5 percentiles widened by 0.15 rad).

Hand joint limits (`hand_angles`, `hand_limit_excess`, `hand_limit_loss`): the one table of human
finger joint ranges, per bone flexion / abduction / twist (stored with the hand synergy asset), for
either hand. GraspPose-Opt, the grasp synthesizer, the synergy and the tests all use it.

Hand synergy (`HandSynergy`): grasp-taxonomy preshapes for the right hand, each a (19, 3)
axis-angle pose (`HAND_BONES['R']`) built by rule from the finger bone axes: in each
bone's zero-pose frame, flexion turns the bone's direction toward the palm normal
(axis = bone direction x palm normal; the thumb curls toward the middle-finger knuckle
instead), abduction turns it within the palm plane away from the middle finger, twist
is about the bone. The synergy basis is the PCA of the preshapes and random convex
mixtures of them: `.decode(coeffs (B, k)) -> (B, 19, 3)`, `.encode(pose) -> (B, k)`,
`.preshape(name)`, `mirror_to_left(pose)`; `.limit_loss(pose)` is `hand_limit_loss`.

Assets: `saga/assets/pose_prior.npz` and `saga/assets/hand_synergy.npz`, built by tools/make_priors.py:
    python -m tools.make_priors body --data data/mocap     # after `synth data mocap --out data/mocap`
    python -m tools.make_priors hand [--png docs/hand_preshapes.png]
"""
from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from saga.body.model import HAND_BONES

ASSETS = Path(__file__).resolve().parents[1] / "assets"
POSE_PRIOR_PATH = ASSETS / "pose_prior.npz"
HAND_SYNERGY_PATH = ASSETS / "hand_synergy.npz"
PRESHAPES = ("open", "power", "spherical", "pinch", "tripod", "lateral")


def _load(path: Path, what: str) -> dict:
    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: missing {what} asset (tools/make_priors.py builds it)")
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


# ----------------------------------------------------------------------------- body GMM
class BodyPosePrior(torch.nn.Module):
    """Gaussian mixture over flattened body_pose (105,). Buffers follow `.to(device)`."""

    def __init__(self, means: np.ndarray, prec_chol: np.ndarray, log_weights: np.ndarray,
                 lo: np.ndarray, hi: np.ndarray):
        super().__init__()
        f = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        self.register_buffer("means", f(means))  # (K, D)
        self.register_buffer("prec_chol", f(prec_chol))  # (K, D, D) L with Sigma^-1 = L L^T
        self.register_buffer("log_weights", f(log_weights))  # (K,)
        self.register_buffer("lo", f(lo))  # (35, 3)
        self.register_buffer("hi", f(hi))
        D = self.means.shape[1]
        logdet = torch.log(torch.diagonal(self.prec_chol, dim1=-2, dim2=-1)).sum(-1)  # 0.5 log|Sigma^-1|
        self.register_buffer("log_norm", logdet - 0.5 * D * math.log(2 * math.pi))

    @classmethod
    def load(cls, path: str | Path = POSE_PRIOR_PATH, device="cpu") -> "BodyPosePrior":
        d = _load(Path(path), "body pose prior")
        return cls(d["means"], d["prec_chol"], d["log_weights"], d["lo"], d["hi"]).to(device)

    def log_prob_components(self, body_pose: torch.Tensor) -> torch.Tensor:
        x = body_pose.reshape(body_pose.shape[0], -1)  # (B, D)
        d = x[:, None, :] - self.means[None]  # (B, K, D)
        m = torch.einsum("bkd,kde->bke", d, self.prec_chol)
        return -0.5 * (m ** 2).sum(-1) + self.log_norm[None] + self.log_weights[None]  # (B, K)

    def nll(self, body_pose: torch.Tensor) -> torch.Tensor:
        """(B, 35, 3) -> (B,) negative log density."""
        return -torch.logsumexp(self.log_prob_components(body_pose), dim=-1)

    def joint_limit_loss(self, body_pose: torch.Tensor) -> torch.Tensor:
        """(B, 35, 3) -> (B,) sum of squared excess (rad^2) outside the measured boxes."""
        return (torch.relu(self.lo - body_pose) ** 2 + torch.relu(body_pose - self.hi) ** 2).sum((-1, -2))


_DEFAULT_PRIOR: dict[str, BodyPosePrior] = {}


def joint_limit_loss(body_pose: torch.Tensor, prior: Optional[BodyPosePrior] = None) -> torch.Tensor:
    """(B, 35, 3) -> (B,) squared excess outside the per-joint limits measured from the mocap."""
    if prior is None:
        key = str(body_pose.device)
        if key not in _DEFAULT_PRIOR:
            _DEFAULT_PRIOR[key] = BodyPosePrior.load(device=body_pose.device)
        prior = _DEFAULT_PRIOR[key]
    return prior.joint_limit_loss(body_pose)


# ----------------------------------------------------------------------------- hand joint limits
# One table for every hand pose: the per-bone flexion / abduction / twist ranges stored in the hand
# synergy asset (tools/make_priors.py `hand_limits`), applied to the components of each bone's
# axis-angle on its flexion / abduction / twist axes. The left hand's axes are the right's
# through the mirror conjugation S (R_L = S R_R S^T with det S = -1, so w_L = -S w_R).
@functools.lru_cache(maxsize=4)
def _hand_limit_table(device: str) -> dict:
    d = _load(HAND_SYNERGY_PATH, "hand synergy")
    ax = torch.as_tensor(d["axes"], dtype=torch.float32)  # (19, 3, 3) rows flexion / abduction / twist
    S = torch.as_tensor(d["mirror_S"], dtype=torch.float32)
    return {"R": ax.to(device), "L": (-ax @ S.transpose(-1, -2)).to(device),
            "lo": torch.as_tensor(d["lo"], dtype=torch.float32).to(device),
            "hi": torch.as_tensor(d["hi"], dtype=torch.float32).to(device)}


def hand_angles(hand: torch.Tensor, side: str = "R") -> torch.Tensor:
    """(B, 19, 3) axis-angle hand pose (HAND_BONES[side]) -> (B, 19, 3) (flexion, abduction, twist), rad."""
    t = _hand_limit_table(str(hand.device))
    return torch.einsum("bjc,jac->bja", hand, t[side].to(hand.dtype))


def hand_limit_excess(hand: torch.Tensor, side: str = "R") -> torch.Tensor:
    """(B, 19, 3) -> (B, 19, 3) how far (rad) each angle lies outside its range (0 inside)."""
    t = _hand_limit_table(str(hand.device))
    a = hand_angles(hand, side)
    return torch.relu(t["lo"].to(a) - a) + torch.relu(a - t["hi"].to(a))


def clamp_hand(hand: torch.Tensor, side: str = "R") -> torch.Tensor:
    """(B, 19, 3) -> (B, 19, 3) the nearest pose inside the ranges: each angle clamped to its range
    (the per-joint axes are orthonormal, so the angles map back by the transpose)."""
    t = _hand_limit_table(str(hand.device))
    a = hand_angles(hand, side)
    a = torch.minimum(torch.maximum(a, t["lo"].to(a)), t["hi"].to(a))
    return torch.einsum("bja,jac->bjc", a, t[side].to(a))


def hand_limit_loss(hand: torch.Tensor, side: str = "R") -> torch.Tensor:
    """(B, 19, 3) -> (B,) squared excess (rad^2) over the human finger joint ranges."""
    return hand_limit_excess(hand, side).square().flatten(1).sum(1)


# ----------------------------------------------------------------------------- hand synergy
class HandSynergy(torch.nn.Module):
    """Low-dimensional right-hand pose space: pose = mean + coeffs @ basis (axis-angle, (19, 3))."""

    def __init__(self, mean: np.ndarray, basis: np.ndarray, axes: np.ndarray, preshapes: dict,
                 lo: np.ndarray, hi: np.ndarray, mirror_S: np.ndarray):
        super().__init__()
        f = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        self.register_buffer("mean", f(mean).reshape(-1))  # (57,)
        self.register_buffer("basis", f(basis))  # (k, 57), orthonormal rows
        self.register_buffer("axes", f(axes))  # (19, 3, 3) rows flexion / abduction / twist
        self.register_buffer("lo", f(lo))  # (19, 3) angle limits
        self.register_buffer("hi", f(hi))
        self.register_buffer("mirror_S", f(mirror_S))  # (19, 3, 3) right -> left conjugation
        self.names = list(preshapes)
        self.register_buffer("preshapes", f(np.stack([preshapes[n] for n in self.names])))  # (P, 19, 3)

    @property
    def dim(self) -> int:
        return self.basis.shape[0]

    @classmethod
    def load(cls, path: str | Path = HAND_SYNERGY_PATH, device="cpu") -> "HandSynergy":
        d = _load(Path(path), "hand synergy")
        names = [str(n) for n in d["names"]]
        return cls(d["mean"], d["basis"], d["axes"], dict(zip(names, d["preshapes"])), d["lo"], d["hi"],
                   d["mirror_S"]).to(device)

    def decode(self, coeffs: torch.Tensor) -> torch.Tensor:
        """(B, k) -> (B, 19, 3) right-hand axis-angle pose."""
        return (self.mean + coeffs @ self.basis).reshape(-1, 19, 3)

    def encode(self, pose: torch.Tensor) -> torch.Tensor:
        """(B, 19, 3) -> (B, k) least-squares coefficients."""
        return (pose.reshape(pose.shape[0], -1) - self.mean) @ self.basis.T

    def preshape(self, name: str) -> torch.Tensor:
        """-> (19, 3) right-hand pose of a named preshape (see `PRESHAPES`)."""
        if name not in self.names:
            raise KeyError(f"unknown preshape {name!r}; have {self.names}")
        return self.preshapes[self.names.index(name)]

    def preshape_coeffs(self, name: str) -> torch.Tensor:
        return self.encode(self.preshape(name)[None])[0]

    def angles(self, pose: torch.Tensor) -> torch.Tensor:
        """(B, 19, 3) axis-angle -> (B, 19, 3) (flexion, abduction, twist) components."""
        return torch.einsum("bjc,jac->bja", pose, self.axes)

    def mirror_to_left(self, pose: torch.Tensor) -> torch.Tensor:
        """(B, 19, 3) right-hand pose -> the mirror-image left-hand pose (for BodyParams.left_hand)."""
        from saga.body.rotations import axis_angle_to_matrix, matrix_to_axis_angle

        S = self.mirror_S
        return matrix_to_axis_angle(S @ axis_angle_to_matrix(pose) @ S.transpose(-1, -2))

    def limit_loss(self, pose: torch.Tensor) -> torch.Tensor:
        """(B, 19, 3) right-hand pose -> (B,): `hand_limit_loss` (the one hand limit table)."""
        return hand_limit_loss(pose, "R")
