"""The checkpoint of a Monte Carlo sweep: an append-only ledger of finished chunks (JSON lines).

File format (version 2): a header line ``{"kind": "collapse-probability-checkpoint", "version": 2, "signature":
{...}}`` (the run settings that change a chunk's tallies, :meth:`ProbabilityRun.signature`), then one line per
finished chunk: ``r``, ``eta`` (the point, as numbers), ``chunk``, ``n_trials``, ``counts`` (per kernel status
code), ``collision_hist`` (``{code: {bin: count}}``, non-empty entries only), ``theta_hist``,
``total_collisions``, ``position_draws``, ``candidates`` (``[trial, theta_deg, collisions]``), ``verifications``
(one list per verified candidate, the fields :data:`VERIFICATION_KEYS` of its
:class:`~collapsecli.core.monte_carlo.verify.Verification`, in the order of the candidates), ``seconds`` and
``verify_seconds``. Version 1 (no verifications) is refused with its version named.

Each line is appended, flushed and fsynced as its chunk finishes (:class:`collapsecli._files.AppendLog`), so a
killed run loses at most the chunks that were running. On resume a torn (unterminated, unparsable) last line is
dropped; every other line must be a consistent chunk record of the run (:func:`record_problem`), else
:class:`InputFileError` names the file and line: a reused chunk goes straight into the published counts.
A chunk is identified by its point (the ``CollisionParams`` of ``r``, ``eta`` and the run's ``I``), its chunk
number and its ``n_trials``.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from collapsecli._files import AppendLog, atomic_write_lines
from collapsecli.core.errors import InputFileError, ParameterError
from collapsecli.core.monte_carlo.chunks import (COLLISION_BINS, COLLISION_HIGH, COLLISION_LOW, N_STATUS,
                                                 OUTCOMES, THETA_BINS, ChunkResult, ChunkSpec)
from collapsecli.core.monte_carlo.verify import VERDICTS, Candidate, Verification
from collapsecli.core.params import CollisionParams

CHECKPOINT_NAME = "checkpoint.jsonl"
CHECKPOINT_KIND = "collapse-probability-checkpoint"
CHECKPOINT_VERSION = 3
#: Versions this program reads: 2 (lines without a digest, before 0.3) and 3 (each line carries its digest).
READABLE_VERSIONS = (2, 3)
#: Key of a chunk line's digest (version 3): an edit of any recorded result (a count, a verdict, an angle) no
#: longer matches it and the checkpoint is refused.
DIGEST_KEY = "digest"
#: The random stream of every checkpoint whose signature names none (written by collapse <= 0.2.0, before the
#: stream was recorded): the recipe's first stream, which the present one still is or must keep replayable.
LEGACY_STREAM = "disks2d/1"

#: Keys of a chunk record: all required except the timings.
_RECORD_KEYS = frozenset({"r", "eta", "chunk", "n_trials", "counts", "collision_hist", "theta_hist",
                          "total_collisions", "position_draws", "candidates", "verifications"})
_TIMING_KEYS = frozenset({"seconds", "verify_seconds"})
_OPTIONAL_RECORD_KEYS = _TIMING_KEYS | {DIGEST_KEY}
#: Fields of a verification entry, in order, with their JSON kind ('int', 'real' (finite or null = NaN), 'str').
VERIFICATION_KEYS = (("trial", "int"), ("verdict", "str"), ("status", "str"), ("rungs", "str"),
                     ("collisions", "int"), ("min_gap", "real"), ("theta_deg", "real"), ("lam", "real"),
                     ("theory", "str"), ("modulus_ratio", "real"), ("residual", "real"), ("tie_collisions", "int"),
                     ("trigger_theory", "str"))
#: Slots of the counts array a trial can end in.
_TRIAL_OUTCOMES = frozenset(code for _, code in OUTCOMES)
#: Fields of a candidate entry: trial number, theta (deg), collisions.
_CANDIDATE_FIELDS = 3


def chunk_to_json(spec: ChunkSpec, result: ChunkResult) -> str:
    """The checkpoint line of a finished chunk."""
    hist = {str(code): {str(b): int(c) for b, c in enumerate(row) if c}
            for code, row in enumerate(result.collision_hist) if row.any()}
    record = {"r": spec.params.r, "eta": spec.params.eta, "chunk": spec.chunk, "n_trials": spec.n_trials,
              "counts": [int(c) for c in result.counts], "collision_hist": hist,
              "theta_hist": [int(c) for c in result.theta_hist], "total_collisions": result.total_collisions,
              "position_draws": result.position_draws,
              "candidates": [[c.trial, c.theta_deg, c.collisions] for c in result.candidates],
              "verifications": [_verification_to_json(v) for v in result.verifications],
              "seconds": result.seconds, "verify_seconds": result.verify_seconds}
    record[DIGEST_KEY] = record_digest(record)
    return json.dumps(record, separators=(",", ":"), allow_nan=False)


def _with_digest(line: str) -> str:
    """A checked chunk line as version 3 writes it: with its digest (a version-2 line gains one on rewrite)."""
    record = json.loads(line)
    if DIGEST_KEY in record:
        return line
    record[DIGEST_KEY] = record_digest(record)
    return json.dumps(record, separators=(",", ":"), allow_nan=False)


def record_digest(record: dict) -> str:
    """sha256 (first 32 hex digits) of a chunk record's canonical JSON, its digest left out."""
    body = {k: v for k, v in record.items() if k != DIGEST_KEY}
    text = json.dumps(body, separators=(",", ":"), sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _verification_to_json(v: Verification) -> list:
    out = []
    for name, kind in VERIFICATION_KEYS:
        value = getattr(v, name)
        if kind == "real":
            value = float(value)
            value = value if math.isfinite(value) else (None if math.isnan(value) else ("inf" if value > 0 else "-inf"))
        out.append(value)
    return out


def _verification_from_json(item: list) -> Verification:
    fields = {}
    for (name, kind), value in zip(VERIFICATION_KEYS, item):
        if kind == "real":
            value = math.nan if value is None else float(value)
        fields[name] = int(value) if kind == "int" else value
    return Verification(**fields)


def chunk_from_json(record: dict) -> ChunkResult:
    """The :class:`ChunkResult` of a checkpoint record that passed :func:`record_problem`."""
    hist = np.zeros((N_STATUS, COLLISION_BINS), dtype=np.int64)
    for code, row in record["collision_hist"].items():
        for b, c in row.items():
            hist[int(code), int(b)] = int(c)
    return ChunkResult(n_trials=int(record["n_trials"]), counts=np.array(record["counts"], dtype=np.int64),
                       collision_hist=hist, theta_hist=np.array(record["theta_hist"], dtype=np.int64),
                       total_collisions=int(record["total_collisions"]),
                       position_draws=int(record["position_draws"]),
                       candidates=tuple(Candidate(int(t), float(th), int(n)) for t, th, n in record["candidates"]),
                       verifications=tuple(_verification_from_json(item) for item in record["verifications"]),
                       seconds=float(record.get("seconds", 0.0)),
                       verify_seconds=float(record.get("verify_seconds", 0.0)))


# ---------------------------------------------------------------------------------------------------------
# validation of one record
# ---------------------------------------------------------------------------------------------------------

def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_real(x) -> bool:
    return (isinstance(x, (int, float)) and not isinstance(x, bool)) and math.isfinite(x)


#: Keys a checkpoint's signature had under earlier names (read back under the current ones): the separation
#: threshold is ``gap_threshold`` in every file (DESIGN.md section 5), it was ``gap`` before 0.3.
SIGNATURE_RENAMED = {"gap": "gap_threshold"}


def _current_names(signature):
    """A checkpoint's signature with its keys (and those of its ``verify`` part) under their current names."""
    if not isinstance(signature, dict):
        return signature
    renamed = {SIGNATURE_RENAMED.get(k, k): v for k, v in signature.items()}
    if isinstance(renamed.get("verify"), dict):
        renamed["verify"] = {SIGNATURE_RENAMED.get(k, k): v for k, v in renamed["verify"].items()}
    return renamed


def _without_timing(record: dict) -> dict:
    return {k: v for k, v in record.items() if k not in _OPTIONAL_RECORD_KEYS}


def _keys_problem(record) -> str:
    if not isinstance(record, dict):
        return "not a JSON object"
    missing = sorted(_RECORD_KEYS - record.keys())
    if missing:
        return f"missing field(s) {', '.join(missing)}"
    extra = sorted(record.keys() - _RECORD_KEYS - _OPTIONAL_RECORD_KEYS)
    if extra:
        return f"unknown field(s) {', '.join(extra)}"
    return ""


def _chunk_problem(record: dict, run) -> str:
    """The point and the chunk's place in the run: ``0 <= chunk < n_chunks``, ``1 <= n_trials <=`` its trials."""
    r, eta, chunk, n = record["r"], record["eta"], record["chunk"], record["n_trials"]
    if not (_is_real(r) and _is_real(eta)):
        return "r and eta must be finite numbers"
    try:
        CollisionParams(r, eta, run.I)
    except ParameterError as exc:
        return f"not a parameter point ({exc})"
    if not _is_int(chunk) or not 0 <= chunk < run.n_chunks:
        return (f"chunk index {chunk!r} outside 0..{run.n_chunks - 1} (--trials {run.trials} at --chunk-size "
                f"{run.chunk_size}; resume with the same --trials or more)")
    most = min(run.chunk_size, run.trials - chunk * run.chunk_size)
    if not _is_int(n) or not 1 <= n <= most:
        return f"n_trials {n!r} of chunk {chunk} outside 1..{most}"
    return ""


def _counts_problem(record: dict) -> str:
    """Outcome counts: non-negative whole numbers, only at trial outcomes, summing to ``n_trials``."""
    counts, n = record["counts"], record["n_trials"]
    if not (isinstance(counts, list) and len(counts) == N_STATUS and all(_is_int(c) and c >= 0 for c in counts)):
        return f"counts must be {N_STATUS} non-negative whole numbers"
    if any(c for code, c in enumerate(counts) if code not in _TRIAL_OUTCOMES):
        return "counts at a status no trial can end with"
    if sum(counts) != n:
        return f"the outcome counts sum to {sum(counts)}, not to the chunk's n_trials {n}"
    return ""


def _collision_hist_problem(record: dict, run) -> str:
    """Rows summing to the outcome counts; their bins bracketing ``total_collisions``."""
    counts, hist = record["counts"], record["collision_hist"]
    if not isinstance(hist, dict):
        return "collision_hist must be an object"
    low = high = 0
    for code_text, row in hist.items():
        if not (code_text.isdigit() and int(code_text) < N_STATUS and isinstance(row, dict)):
            return f"collision_hist has a bad status key {code_text!r}"
        total = 0
        for bin_text, c in row.items():
            if not (bin_text.isdigit() and int(bin_text) < COLLISION_BINS and _is_int(c) and c > 0):
                return f"collision_hist[{code_text}] has a bad entry {bin_text!r}: {c!r}"
            total += c
            low += int(COLLISION_LOW[int(bin_text)]) * c
            high += int(COLLISION_HIGH[int(bin_text)]) * c
        if total != counts[int(code_text)]:
            return f"collision_hist[{code_text}] sums to {total}, not to counts[{code_text}] = {counts[int(code_text)]}"
    for code, c in enumerate(counts):
        if c and str(code) not in hist:
            return f"collision_hist has no row for the {c} trials of status {code}"
    total_collisions = record["total_collisions"]
    most = min(high, record["n_trials"] * run.recipe.max_collisions)
    if not _is_int(total_collisions) or not low <= total_collisions <= most:
        return f"total_collisions {total_collisions!r} disagrees with collision_hist"
    return ""


def _theta_and_draws_problem(record: dict, collapses: int) -> str:
    theta = record["theta_hist"]
    if not (isinstance(theta, list) and len(theta) == THETA_BINS and all(_is_int(c) and c >= 0 for c in theta)):
        return f"theta_hist must be {THETA_BINS} non-negative whole numbers"
    if sum(theta) != collapses:
        return f"theta_hist sums to {sum(theta)}, not to the {collapses} collapses"
    draws = record["position_draws"]
    if not _is_int(draws) or draws < record["n_trials"]:
        return f"position_draws {draws!r} below n_trials {record['n_trials']}"
    return ""


def _candidates_problem(record: dict, run, collapses: int) -> str:
    """Exactly ``min(collapses, verify_max)`` candidates inside the chunk, with plausible theta and collisions."""
    candidates, chunk, n = record["candidates"], record["chunk"], record["n_trials"]
    expected = collapses if run.verify_max is None else min(collapses, run.verify_max)
    if not isinstance(candidates, list):
        return "candidates must be a list"
    if len(candidates) != expected:
        return f"expected {expected} candidate collapse(s), found {len(candidates)}"
    first = chunk * run.chunk_size
    for item in candidates:
        if not (isinstance(item, list) and len(item) == _CANDIDATE_FIELDS and _is_int(item[0])
                and _is_real(item[1]) and _is_int(item[2])):
            return f"bad candidate {item!r}"
        trial, angle, collisions = item
        if not (first <= trial < first + n and 0.0 <= angle <= 180.0 and 1 <= collisions <= run.recipe.max_collisions):
            return f"candidate {item!r} outside chunk {chunk} (trials {first}..{first + n - 1}) or out of range"
    return ""


def _verification_problem(item, trial_numbers) -> str:
    if not (isinstance(item, list) and len(item) == len(VERIFICATION_KEYS)):
        return f"bad verification {item!r}"
    for (name, kind), value in zip(VERIFICATION_KEYS, item):
        good = {"int": _is_int(value), "str": isinstance(value, str),
                "real": value is None or value in ("inf", "-inf") or _is_real(value)}[kind]
        if not good:
            return f"verification field {name} {value!r} is not a {kind}"
    if item[1] not in VERDICTS:
        return f"unknown verdict {item[1]!r}"
    if item[0] not in trial_numbers:
        return f"verification of trial {item[0]} which is not a candidate of the chunk"
    return ""


def _verifications_problem(record: dict, run) -> str:
    """One verification per candidate, in order, when the run verifies; none otherwise."""
    items = record["verifications"]
    if not isinstance(items, list):
        return "verifications must be a list"
    expected = len(record["candidates"]) if run.verify else 0
    if len(items) != expected:
        return f"expected {expected} verification(s), found {len(items)}"
    trials = [c[0] for c in record["candidates"]]
    for item, trial in zip(items, trials):
        problem = _verification_problem(item, {trial})
        if problem:
            return problem
    return ""


def record_problem(record, run) -> str:
    """What is wrong with one checkpoint chunk record of ``run`` ('' if nothing).

    Checks keys and types; the point and the chunk's place in the run; the outcome counts; the collision
    histogram against the counts and ``total_collisions``; the theta histogram against the collapses;
    ``n_trials <= position_draws``; the candidates; and that ``seconds`` is a duration.
    """
    problem = _keys_problem(record) or _chunk_problem(record, run) or _counts_problem(record)
    if problem:
        return problem
    collapses = record["counts"][dict(OUTCOMES)["collapsed"]]
    problem = (_collision_hist_problem(record, run) or _theta_and_draws_problem(record, collapses)
               or _candidates_problem(record, run, collapses) or _verifications_problem(record, run))
    if problem:
        return problem
    for key in _TIMING_KEYS:
        seconds = record.get(key, 0.0)
        if not _is_real(seconds) or seconds < 0:
            return f"{key} {seconds!r} is not a finite duration >= 0"
    return ""


# ---------------------------------------------------------------------------------------------------------
# the ledger
# ---------------------------------------------------------------------------------------------------------

class Checkpoint:
    """The ledger of finished chunks of ``run`` at ``path`` (see the module docstring).

    ``resume=False`` refuses an existing file (it holds an earlier run); ``resume=True`` reuses its chunks when
    the header's signature equals ``run.signature()``. The file is then rewritten cleanly (header + every intact
    line) so that a torn tail cannot glue onto the next append.
    """

    def __init__(self, path: Path, run, resume: bool):
        self.path = Path(path)
        self.run = run
        self.signature = run.signature()
        self.finished: dict[tuple, dict] = {}
        lines = []
        if self.path.exists():
            if not resume:
                raise InputFileError(self.path, "holds the checkpoint of an earlier run: pass --resume to continue "
                                     "it, or choose another --out folder")
            lines = self._load()
        header = json.dumps({"kind": CHECKPOINT_KIND, "version": CHECKPOINT_VERSION,
                             "signature": self.signature}, separators=(",", ":"))
        atomic_write_lines(self.path, [header, *lines])
        self._log = AppendLog(self.path)

    def _key(self, record: dict) -> tuple:
        return (CollisionParams(record["r"], record["eta"], self.run.I), record["chunk"], record["n_trials"])

    def _read_lines(self) -> list[str]:
        try:
            return self.path.read_text(encoding="utf-8").split("\n")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputFileError(self.path, f"cannot read the checkpoint ({exc})") from None

    def _check_header(self, line: str) -> None:
        try:
            header = json.loads(line)
        except (json.JSONDecodeError, RecursionError):  # a hostile nesting depth is a bad line too
            raise InputFileError(self.path, "not a collapse probability checkpoint (bad header line)") from None
        if not isinstance(header, dict) or header.get("kind") != CHECKPOINT_KIND:
            raise InputFileError(self.path, "not a collapse probability checkpoint")
        if header.get("version") not in READABLE_VERSIONS:
            raise InputFileError(self.path, f"line 1: checkpoint version {header.get('version')!r}, this program "
                                 f"reads versions {', '.join(map(str, READABLE_VERSIONS))}")
        self._needs_digest = header.get("version") >= 3
        theirs = _current_names(header.get("signature"))
        if isinstance(theirs, dict) and "stream" not in theirs:  # written before the stream was recorded: its one
            theirs = {"stream": LEGACY_STREAM, **theirs}       # stream then
        if theirs != self.signature:
            theirs = theirs if isinstance(theirs, dict) else {}
            diff = ", ".join(f"{k}: checkpoint {theirs.get(k)!r} vs now {v!r}" for k, v in self.signature.items()
                             if theirs.get(k) != v)
            raise InputFileError(self.path, f"was written with different settings ({diff}); resume with the "
                                 "same random stream (collapse version), --seed, --chunk-size, --I, --nu, --gap, "
                                 "--max-collisions and the same verification options (--verify/--no-verify, "
                                 "--verify-max, --verify-gap, --verify-digits), or start the new run in another --out "
                                 "folder (this checkpoint stays good)")

    def _load(self) -> list[str]:
        raw = self._read_lines()
        self._check_header(raw[0])
        kept = []
        last = len(raw) - 1  # raw[last] is '' when the file ends with a newline, else an unterminated line
        for number, line in enumerate(raw[1:], start=2):
            if line.strip() and self._take(number, line, torn_ok=number - 1 == last):
                kept.append(_with_digest(line))
        return kept

    def _take(self, number: int, line: str, torn_ok: bool) -> bool:
        """Check line ``number`` and note its chunk; False for a torn last line or a repeat of a chunk."""
        try:
            record = json.loads(line)
        except (json.JSONDecodeError, RecursionError):
            if torn_ok:  # the unterminated last line, torn by a kill: that chunk is run again
                return False
            raise InputFileError(self.path, f"line {number}: not a JSON chunk record; the checkpoint is "
                                 "damaged (remove it to start afresh)") from None
        problem = record_problem(record, self.run) if isinstance(record, dict) else "not a JSON object"
        if not problem and (DIGEST_KEY in record or self._needs_digest) and \
                record.get(DIGEST_KEY) != record_digest(record):
            problem = "its recorded results do not match the line's digest (edited)"
        if problem:
            raise InputFileError(self.path, f"line {number}: {problem}; the checkpoint is damaged or was "
                                 "edited (remove it to start afresh)")
        key = self._key(record)
        if key in self.finished:  # the same chunk twice: harmless if identical (chunks are deterministic)
            if _without_timing(self.finished[key]) != _without_timing(record):
                raise InputFileError(self.path, f"line {number}: chunk {key[1]} at r = {record['r']!r}, eta = "
                                     f"{record['eta']!r} is recorded twice with different tallies")
            return False
        self.finished[key] = record
        return True

    def lookup(self, spec: ChunkSpec) -> ChunkResult | None:
        """The recorded result of ``spec``'s chunk, or None if it is not in the ledger."""
        record = self.finished.get((spec.params, spec.chunk, spec.n_trials))
        return None if record is None else chunk_from_json(record)

    def has(self, spec: ChunkSpec) -> bool:
        return (spec.params, spec.chunk, spec.n_trials) in self.finished

    def append(self, spec: ChunkSpec, result: ChunkResult) -> None:
        """Record a finished chunk (flushed and fsynced before this returns)."""
        self._log.append(chunk_to_json(spec, result))

    def close(self) -> None:
        self._log.close()
