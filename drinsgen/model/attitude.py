"""Small batched rotation helpers: skew matrices, elementary rotations, Euler angles, and
the small-angle attitude error between two direction-cosine matrices."""

import torch

from .batched import matmul


def skew(v: torch.Tensor) -> torch.Tensor:
    """(…, 3) → (…, 3, 3) with ``skew(a) @ b == a × b``.

    Parameters
    ----------
    v : (…, 3)
        Vectors a.

    Returns
    -------
    (…, 3, 3): a× = [[0, −a_z, a_y], [a_z, 0, −a_x], [−a_y, a_x, 0]].
    """
    z = torch.zeros_like(v[..., 0])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return torch.stack(
        [torch.stack([z, -w, y], -1), torch.stack([w, z, -x], -1), torch.stack([-y, x, z], -1)],
        dim=-2,
    )


def axis_rotation(axis: int, angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrix for a right-handed rotation by ``angle`` (rad) about a frame axis.

    Parameters
    ----------
    axis : {0, 1, 2}
        The frame axis (x, y, z).
    angle : (…) tensor
        The rotation angle (rad).

    Returns
    -------
    (…, 3, 3): ``C`` such that ``C @ v_rotated = v_fixed``, i.e. the direction-cosine matrix
    from the rotated frame to the fixed one.
    """
    c, s = torch.cos(angle), torch.sin(angle)
    o, z = torch.ones_like(angle), torch.zeros_like(angle)
    if axis == 0:
        rows = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == 1:
        rows = [[c, z, s], [z, o, z], [-s, z, c]]
    elif axis == 2:
        rows = [[c, -s, z], [s, c, z], [z, z, o]]
    else:
        raise ValueError(f"axis must be 0, 1 or 2, got {axis}")
    return torch.stack([torch.stack(r, -1) for r in rows], dim=-2)


def body_to_nav(roll: torch.Tensor, pitch: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """C_b^n for an ENU navigation frame and a right-forward-up body frame (rad).

    ``heading`` is clockwise from north (the mariner's convention); the matrix is
    ``Rz(-heading) Rx(pitch) Ry(roll)``, so at zero roll and pitch the forward axis
    (body y) points to ``[sin ψ, cos ψ, 0]`` in ENU.

    Parameters
    ----------
    roll, pitch, heading : (…) tensor
        The Euler angles (rad), broadcast against each other; heading ψ clockwise from
        north.

    Returns
    -------
    (…, 3, 3): C_b^n.
    """
    return matmul(matmul(axis_rotation(2, -heading), axis_rotation(0, pitch)), axis_rotation(1, roll))


def attitude_error(c_computed: torch.Tensor, c_true: torch.Tensor) -> torch.Tensor:
    """φ (…, 3) rad with C_computed = (I − φ×) C_true (the phi-angle convention of the error
    model): φ× is the antisymmetric part of I − C_computed C_trueᵀ (first order in φ).

    Parameters
    ----------
    c_computed : (…, 3, 3)
        The computed direction-cosine matrix.
    c_true : (…, 3, 3)
        The true one (broadcast against ``c_computed``).

    Returns
    -------
    (…, 3): φ (rad).
    """
    a = -(c_computed @ c_true.transpose(-1, -2))
    return 0.5 * torch.stack([a[..., 2, 1] - a[..., 1, 2], a[..., 0, 2] - a[..., 2, 0],
                              a[..., 1, 0] - a[..., 0, 1]], -1)


__all__ = ["skew", "axis_rotation", "body_to_nav", "attitude_error"]
