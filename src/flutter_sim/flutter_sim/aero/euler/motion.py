"""Kinematics of the section on the CFD grid: mode displacements, transpiration, ALE grids.

Coordinates as in `grid`: x from the leading edge, y up, in nominal chords; the section's
chord is TRAILING_EDGE_X, its semichord b = TRAILING_EDGE_X / 2, mid-chord at x = b. The
aeroelastic coordinates [h/b, alpha, beta] (DESIGN.md: h positive down, alpha nose up, beta
trailing edge down) move a surface point r by

* plunge: (0, -h);
* pitch: rotation by -alpha (clockwise) about the elastic axis (x_ea, 0), x_ea = b (1 + a);
* flap, plain (order 1): rotation by -beta about the hinge (x_h, 0), x_h = b (1 + c), of the
  points aft of the hinge; morphing (order n >= 2): the camber line
  y_c = -l tan(beta) ((x - x_h)/l)^n (l = b (1 - c)) added to the thickness (a vertical shift).

Linearized, these are the mode shapes of DESIGN.md: the y-displacement per unit coordinate is
-b [1, (x^ - a), phi_n(x^)] with x^ = (x - b)/b.
"""
import numpy as np

from .grid import TRAILING_EDGE_X
from .solver import grid_metrics

SEMICHORD = 0.5 * TRAILING_EDGE_X
MOTION_MODES = ("transpiration", "ale")


class SectionKinematics:
    """Displacement fields of the section with elastic axis `a`, hinge `c`, flap order n.

    Parameters
    ----------
    a, c : float
        Elastic axis and hinge [semichords aft of mid-chord].
    flap_order : int
    """

    def __init__(self, a, c, flap_order):
        self.a, self.c, self.order = float(a), float(c), int(flap_order)
        b = SEMICHORD
        self.x_ea = b * (1.0 + self.a)
        self.x_hinge = b * (1.0 + self.c)
        self.flap_length = b * (1.0 - self.c)

    def modes(self, x, y):
        """Linear mode displacements per unit [h/b, alpha, beta] at points (x, y).

        Returns
        -------
        ndarray, shape (3, 2, n): [dof, (dx, dy), point]
        """
        x, y = np.asarray(x, float), np.asarray(y, float)
        b = SEMICHORD
        modes = np.zeros((3, 2) + x.shape)
        modes[0, 1] = -b
        modes[1, 0] = y
        modes[1, 1] = -(x - self.x_ea)
        aft = x > self.x_hinge
        if self.order == 1:
            modes[2, 0] = np.where(aft, y, 0.0)
            modes[2, 1] = np.where(aft, -(x - self.x_hinge), 0.0)
        else:
            xi = np.clip((x - self.x_hinge) / self.flap_length, 0.0, None)
            modes[2, 1] = -self.flap_length * xi**self.order
        return modes

    def displaced(self, x, y, xi):
        """Exact positions of points (x, y) of the rest section moved to xi = [h/b, alpha, beta].

        The flap deflects first (in the section frame), then the section pitches about the
        elastic axis and plunges.
        """
        h_over_b, alpha, beta = xi
        x, y = np.asarray(x, float), np.asarray(y, float)
        aft = x > self.x_hinge
        if self.order == 1:
            cb, sb = np.cos(beta), np.sin(beta)
            dx, dy = x - self.x_hinge, y
            xf = np.where(aft, self.x_hinge + cb * dx + sb * dy, x)
            yf = np.where(aft, -sb * dx + cb * dy, y)
        else:
            xi_f = np.clip((x - self.x_hinge) / self.flap_length, 0.0, None)
            xf, yf = x, y - self.flap_length * np.tan(beta) * xi_f**self.order
        ca, sa = np.cos(alpha), np.sin(alpha)
        dx, dy = xf - self.x_ea, yf
        return (self.x_ea + ca * dx + sa * dy, -sa * dx + ca * dy - h_over_b * SEMICHORD)


def flap_blending(x, y, radius=1.0):
    """Weight of the wall displacement carried by each grid node (ni, nj + 1).

    1 on the wall, decaying along each grid line to 0 at arc length `radius` [chords] by a
    raised cosine (smooth), so the flap deforms the mesh only near the airfoil.
    """
    arc = np.concatenate([np.zeros((x.shape[0], 1)),
                          np.cumsum(np.hypot(np.diff(x, axis=1), np.diff(y, axis=1)), axis=1)], axis=1)
    t = np.clip(arc / radius, 0.0, 1.0)
    return 0.5 + 0.5 * np.cos(np.pi * t)


def flap_deformed_nodes(kinematics, x0, y0, blend, beta):
    """Nodes (ni, nj + 1) of the rest grid (x0, y0) deformed by the flap deflection beta.

    The wall nodes (j = 0, where `blend` is 1) move exactly as `SectionKinematics.displaced`
    moves them; the interior follows with the weight `blend` (`flap_blending`):

    * plain flap (order 1): each node is carried by its wall node's displacement along its
      grid line (the flap's rotation is rigid on the flap, so neighbouring lines move alike
      except at the hinge, where the wall itself sets the limit: the lower surface aft of the
      hinge runs into the fixed one when t sin(beta) exceeds the wall spacing, about 40 deg on
      G1);
    * morphing flap (order n >= 2): the node moves down by the camber line at its own
      abscissa, y -= blend l tan(beta) xi^n with xi = (x - x_h)/l clipped to [0, 1] (constant
      aft of the trailing edge), a vertical shear whose Jacobian 1 - l tan(beta) xi^n d(blend)/dy
      does not involve the camber's steep slope (n tan(beta) at the trailing edge). Carrying the
      wall node's displacement instead folds the trailing-edge cells, where the O-grid lines fan
      out from the wall nearly tangentially (2 cells at 23-25 deg of morph4 on G0).

    Parameters
    ----------
    kinematics : SectionKinematics
    x0, y0 : ndarray (ni, nj + 1)
        Rest grid nodes.
    blend : ndarray (ni, nj + 1)
        Weight of the wall displacement at each node (1 on the wall).
    beta : float
        Flap deflection [rad].
    """
    if beta == 0.0:
        # exactly the rest grid: the plain flap's rotation by 0 about the hinge moves nodes at
        # round-off, which would make a flap-free motion's flow depend on the flap kind
        return x0.copy(), y0.copy()
    if kinematics.order == 1:
        xw0, yw0 = x0[:, 0], y0[:, 0]
        xf_wall, yf_wall = kinematics.displaced(xw0, yw0, (0.0, 0.0, beta))
        return x0 + blend * (xf_wall - xw0)[:, None], y0 + blend * (yf_wall - yw0)[:, None]
    xi_f = np.clip((x0 - kinematics.x_hinge) / kinematics.flap_length, 0.0, 1.0)
    return x0.copy(), y0 - blend * (kinematics.flap_length * np.tan(beta)) * xi_f**kinematics.order


def swept_face_areas(x0, y0, x1, y1):
    """Areas swept by the faces when nodes move linearly from (x0, y0) to (x1, y1).

    Signed along each face's area vector (`solver.grid_metrics` orientation), exact for
    straight faces: mean endpoint displacement dotted with the mid-time area vector.

    Returns
    -------
    swept_i : (ni, nj); swept_j : (ni, nj + 1)
    """
    xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    sxi, syi, sxj, syj, _ = grid_metrics(xm, ym)
    dx, dy = x1 - x0, y1 - y0
    dxp, dyp = np.vstack([dx, dx[:1]]), np.vstack([dy, dy[:1]])
    swept_i = 0.5 * (dx[:, :-1] + dx[:, 1:]) * sxi + 0.5 * (dy[:, :-1] + dy[:, 1:]) * syi
    swept_j = 0.5 * (dxp[:-1] + dxp[1:]) * sxj + 0.5 * (dyp[:-1] + dyp[1:]) * syj
    return swept_i, swept_j
