"""Body model adapter over Anny, marker sets, vertex sets and pose priors."""
from saga.body.model import BODY_BONES, EYE_BONES, FORWARD, HAND_BONES, BodyModel, BodyOutput, BodyParams, default_body

__all__ = ["BodyModel", "BodyParams", "BodyOutput", "default_body", "BODY_BONES", "HAND_BONES", "EYE_BONES", "FORWARD"]
