"""Integer status codes that kernels return; :mod:`collapsecli.core.status` gives them names and messages."""

RUNNING = 0  # chunk finished, the run goes on
FLEW_APART = 1  # no future collision is possible
COLLAPSED = 2  # separation criterion fired (gap below threshold right after a collision)
MAX_COLLISIONS = 3  # collision cap reached
PRECISION_LOST = 4  # overlap beyond round-off, negative or zero-progress time, time origin too large
MAX_EVENTS = 5  # event cap of a chunk reached (runaway cell crossings)
WALL_TIME = 6  # wall-time cap reached (set by the Python driver, never by a kernel)
INTERRUPTED = 7  # SIGINT/SIGTERM (set by the Python driver, never by a kernel)
