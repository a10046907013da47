"""The TC model: many-body runs that go on through inelastic collapse (Luding & McNamara 1998).

A disk that collided less than a contact duration ``t_c`` before is taken to be still in contact with its
neighbours; its next collision dissipates nothing. Contacts stay instantaneous and the hard-disk dynamics
between collisions is exact; the diverging sequence of collisions of a collapse is cut off, because it would
need collisions ever closer in time.

The rule implemented (options ``--tc T`` and ``--tc-tangential smooth|rough``):

- **Test on both partners' last collisions (the either-partner rule).** A collision of disks i and j at time t is
  TC-elastic if ``t - t_i < t_c`` or ``t - t_j < t_c``, where ``t_i`` is the time of disk i's previous collision
  (with anyone). A disk that has not collided yet never makes a collision elastic.
- **Both partners stamped at every collision, elastic or not:** ``t_i = t_j = t`` afterwards, so a disk in
  sustained rapid contact (a cluster) stays elastic.
- **Coefficients of a TC-elastic collision:** normal restitution ``r -> 1``; the tangential one by
  ``--tc-tangential``: ``smooth`` (default) ``eta -> +1`` (no tangential impulse, spins unchanged), or ``rough``
  ``eta -> -1`` (perfectly rough and elastic). Both conserve the energy exactly. For smooth disks (``eta = 1``,
  no spins) the choice does not arise: a TC-elastic collision is ``r = 1``.
- ``t_c`` is a physical time in the run's units (R = 1, initial ``<v_x^2> = 1``); the engine's velocity
  rescaling does not change it. ``t_c = 0`` is the plain model, bit for bit.

Sources:

- S. Luding and S. McNamara, "How to handle the inelastic collapse of a dissipative hard-sphere gas with the
  TC model", Granular Matter 1, 113-128 (1998), arXiv cond-mat/9810009: dissipation only if the time since the
  last contact exceeds t_c (the abstract; the either-partner reading of the paper follows the per-particle
  statement of the model).
- DynamO (github.com/dynamomd/DynamO, ``src/dynamo/dynamo/dynamics/gravity.cpp``): the same either-partner test
  (``systemTime - tcList[p1] < tc || systemTime - tcList[p2] < tc``), both partners stamped at every collision;
  for rough spheres it uses ``e = 1, et = -1``, which in DynamO's convention (the contact-point tangential
  velocity becomes ``et`` times itself) is our ``eta = -1``: ``--tc-tangential rough``.
- S. McNamara and S. Luding, "Energy nonequipartition in systems of inelastic, rough spheres", PRE 58, 2247
  (1998), which runs rough particles with TC. Our recollection (not checked against the full text, which was not
  available when this was written) is that Luding's rough-particle papers write the elastic TC collision as
  ``r = 1, beta = -1``; in their convention (``beta = -eta``) that is smooth, our default. Conversion table for
  reading them: ``beta = -1`` -> ``eta = +1`` -> ``smooth``; ``beta = +1`` -> ``eta = -1`` -> ``rough``.

Why smooth is the default: a smooth elastic collision exchanges no energy between translation and rotation, so
TC changes the ratio ``R = T_rot / T_tr`` only by removing dissipative collisions. A rough elastic collision
drives each pair toward equipartition (the fixed point of ``r = 1, eta = -1`` is ``R = 1``), which inside
clusters, where most collisions are TC-elastic, would pull the measured R toward 1. ``rough`` reproduces
DynamO; the difference between the two is the systematic uncertainty of R in clusters.
"""

from __future__ import annotations

from dataclasses import dataclass

from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams, check_range

#: The tangential coefficient ``eta`` of a TC-elastic collision, by ``--tc-tangential``.
TC_TANGENTIAL = {"smooth": 1.0, "rough": -1.0}
#: Default ``--tc-tangential`` (see the module doc for the reason).
DEFAULT_TC_TANGENTIAL = "smooth"


@dataclass(frozen=True)
class TCModel:
    """The TC model of a many-body run: contact duration ``contact_time`` (physical time; 0: off) and the
    tangential coefficient of a TC-elastic collision (``tangential``: 'smooth' eta = +1 or 'rough' eta = -1).

    Error messages name the CLI options ``tc`` and ``tc_tangential``.
    """

    contact_time: float = 0.0
    tangential: str = DEFAULT_TC_TANGENTIAL

    def __post_init__(self):
        object.__setattr__(self, "contact_time", check_range("tc", self.contact_time, 0.0))
        if self.tangential not in TC_TANGENTIAL:
            raise ParameterError("tc_tangential", self.tangential, "smooth or rough")

    @property
    def active(self) -> bool:
        return self.contact_time > 0.0

    def elastic_params(self, params: CollisionParams) -> CollisionParams:
        """The collision rule of a TC-elastic collision of a run with ``params``: r = 1 and eta = +-1 (smooth
        disks stay smooth)."""
        eta = TC_TANGENTIAL[self.tangential] if params.rotating else 1.0
        return CollisionParams(1.0, eta, params.I)

    def kernel_rule(self, params: CollisionParams) -> tuple:
        """``(tc, a_n, a_t, b_w)`` of the kernel's rule tuple (the elastic coefficients of a TC collision)."""
        return (self.contact_time, *(float(c) for c in self.elastic_params(params).coefficients()))
