"""Many-body event-driven simulation of rough inelastic disks in a periodic box (paper Sec. V, Fig. 6).

N disks (unit radius and mass, contact at centre distance 2, scalar spins; DESIGN.md section 2) in a periodic
square box of side ``L = sqrt(N pi / nu)`` at area fraction ``nu`` collide by the rule of paper eq. (1) until the
separation criterion (McNamara & Young) declares an inelastic collapse: right after a collision, the next
collision's pair had a surface gap below ``gap_threshold``.

Modules (every public name is re-exported here, so ``from collapsecli.core import many_body as mb`` is the API):

- :mod:`.scene` - the box and its cells, :class:`ManyBodyState`, :func:`initial_state`, :func:`check_state`
  (state files: :func:`collapsecli.io.scenes.read_state`, :func:`~collapsecli.io.scenes.write_state`);
- :mod:`.kinetic` - references: :func:`henderson_contact_value`, :func:`enskog_collision_frequency`,
  :func:`cooling_per_collision`, :func:`homogeneous_cooling`, :func:`asymptotic_ratio` (R*), :func:`haff_law`,
  the crossings per collision of the runaway guard;
- :mod:`.engine` - :class:`Engine` (the kernel's arrays, one chunk call, observables) and its checkpoint
  (:func:`save_checkpoint`, :func:`load_checkpoint`);
- :mod:`.analysis` - :func:`confirm_trigger` (a collapse cascade or a false alarm) and :func:`collapse_line`;
- :mod:`.driver` - :class:`RunSettings`, :func:`simulate` -> :class:`ManyBodyResult` (``tables()``,
  ``summary()``), :func:`resume` (the bit-for-bit continuation of an interrupted or capped run);
- :mod:`.structure` - clusters, S(k) and vorticity of ``--snapshots`` (:func:`~.structure.measure`);
- :mod:`.tc` - :class:`TCModel`, the TC model (Luding & McNamara 1998) that lets runs go on through collapse: the
  rule and its sources;
- :mod:`.twin` - :func:`brute_force_run`, the slow, obviously correct O(N^2) twin of the engine;
- :mod:`.verify` - :func:`verify_trigger`, :func:`verify_cluster`, :func:`run_isolated`: a raw trigger verified
  in extended precision (the cascade's cluster, taken from a float64 re-run and continued isolated in mpmath):
  'real' (verified collapse), 'false_alarm' or 'undecided';
- :mod:`.ensemble` - :func:`ensemble`, :func:`check_ensemble`: the fraction of runs that collapse against r
  (over the decided runs; runs cut short are counted apart), on the shared back-end.

Units: lengths in disk radii R, masses in m, time in R / v0 where the initial translational temperature is
``T0 = <v_x^2> = 1`` (k_B = 1, so T is the mean square of one velocity component); spins in v0 / R. Temperatures:
``T_tr = sum |v|^2 / (2N)`` and ``T_rot = I sum w^2 / N`` (one rotational degree of freedom per disk).
"""

from collapsecli.core.many_body.analysis import (CASCADE_GAP, CONFIRM_WINDOW, LAST_COLLISIONS, CollapseLine,
                                                 Confirmation, collapse_line, confirm_trigger)
from collapsecli.core.many_body.driver import (CONFIRMED_COLLAPSE, CRITERION_FALSE_ALARM, MAX_VERIFICATIONS,
                                               NO_COLLAPSE, PASSED_KEEP, UNDECIDED, VERIFIED_COLLAPSE, CHUNK_SECONDS, DEFAULT_THRESHOLD, MAX_COLLISIONS_CAP,
                                               MAX_KEEP_EVENTS, MIN_THRESHOLD, WOULD_BE_KEEP, ManyBodyResult,
                                               RunSettings, check_snapshots, resume, simulate, tc_share_series)
from collapsecli.core.many_body.critical import CriticalResult, Crossing, critical_r
from collapsecli.core.many_body.engine import (CHECKPOINT_INTERVAL, CHECKPOINT_NAME, CHECKPOINT_VERSION,
                                               ENGINE_ARRAYS, Checkpoint, Engine, load_checkpoint, save_checkpoint)
from collapsecli.core.many_body.ensemble import (CAPPED_STATUS, MAX_SEEDS, UNDECIDED_STATUSES, EnsembleResult,
                                                 EnsembleSpec, check_ensemble, ensemble, member_decided,
                                                 member_seed, run_member)
from collapsecli.core.many_body.kinetic import (RUNAWAY_FACTOR, asymptotic_ratio, cooling_matrix,
                                                cooling_per_collision, cooling_per_collision_series,
                                                cooling_reference, enskog_collision_frequency,
                                                expected_crossings_per_collision, haff_law, henderson_contact_value,
                                                homogeneous_cooling, runaway_event_cap)
from collapsecli.core.many_body.scene import (BYTES_PER_CELL, BYTES_PER_DISK, CELL_MARGIN, DEFAULT_NU,
                                              MEMORY_BUDGET, MIN_CELLS, PLACEMENTS, RSA_ATTEMPTS_PER_DISK,
                                              RSA_MAX_NU, ManyBodyState, box_side, cell_layout,
                                              check_area_fraction, check_disk_count, check_state, initial_state,
                                              max_disks, spatial_order)
from collapsecli.core.many_body.structure import CLUSTER_GAP, Snapshot
from collapsecli.core.many_body.tc import DEFAULT_TC_TANGENTIAL, TC_TANGENTIAL, TCModel
from collapsecli.core.many_body.twin import brute_force_run, engine_run
from collapsecli.core.many_body.verify import (DEFAULT_VERIFY_GAP, MIN_VERIFY_GAP, VERDICT_WORDS, Cluster,
                                               ClusterVerification, IsolatedRun, SnapshotKeeper,
                                               VerificationStopped, cascade_disks,
                                               run_isolated, take_cluster, verify_cluster, verify_trigger)
from collapsecli.core.run import Progress
from collapsecli.core.stats import wilson_interval

__all__ = [
    "CriticalResult", "Crossing", "critical_r", "CONFIRMED_COLLAPSE", "CRITERION_FALSE_ALARM", "MAX_VERIFICATIONS", "NO_COLLAPSE", "PASSED_KEEP", "UNDECIDED",
    "VERIFIED_COLLAPSE", "VerificationStopped", "Cluster", "ClusterVerification", "DEFAULT_VERIFY_GAP", "IsolatedRun", "MIN_VERIFY_GAP", "SnapshotKeeper",
    "VERDICT_WORDS", "cascade_disks", "run_isolated", "take_cluster", "verify_cluster", "verify_trigger",
    "BYTES_PER_CELL", "BYTES_PER_DISK", "CAPPED_STATUS", "CASCADE_GAP", "CELL_MARGIN", "CHECKPOINT_INTERVAL",
    "CHECKPOINT_NAME", "CHECKPOINT_VERSION", "CHUNK_SECONDS", "CLUSTER_GAP", "CONFIRM_WINDOW", "Checkpoint",
    "CollapseLine", "Confirmation", "DEFAULT_NU", "DEFAULT_TC_TANGENTIAL", "DEFAULT_THRESHOLD", "ENGINE_ARRAYS",
    "Engine", "EnsembleResult", "EnsembleSpec", "LAST_COLLISIONS", "MAX_COLLISIONS_CAP", "MAX_KEEP_EVENTS",
    "MAX_SEEDS", "MEMORY_BUDGET", "MIN_CELLS", "MIN_THRESHOLD", "ManyBodyResult", "ManyBodyState", "PLACEMENTS",
    "Progress", "RSA_ATTEMPTS_PER_DISK", "RSA_MAX_NU", "RUNAWAY_FACTOR", "RunSettings", "Snapshot", "TCModel",
    "TC_TANGENTIAL", "UNDECIDED_STATUSES", "WOULD_BE_KEEP", "asymptotic_ratio", "box_side", "brute_force_run",
    "cell_layout", "check_area_fraction", "check_disk_count", "check_ensemble", "check_snapshots", "check_state",
    "collapse_line", "confirm_trigger", "cooling_matrix", "cooling_per_collision", "cooling_per_collision_series",
    "cooling_reference", "engine_run", "ensemble", "enskog_collision_frequency", "expected_crossings_per_collision",
    "haff_law", "henderson_contact_value", "homogeneous_cooling", "initial_state", "load_checkpoint", "max_disks",
    "member_decided", "member_seed", "resume", "run_member", "runaway_event_cap", "save_checkpoint", "simulate",
    "spatial_order", "tc_share_series", "wilson_interval",
]
