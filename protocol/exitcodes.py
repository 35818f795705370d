"""The exit codes of every command (start_sitl.sh / launch_sitl.py, `ground`, `ground log`): one scheme.

    0    OK             done: the run completed; the vehicle acknowledged the command and did it
    1    FAILED         accepted but not done: a process of the run failed; the vehicle did not do it
    2    BAD_ARGS       bad arguments, caught before anything starts or is sent (unknown option, parameter
                        or simulator key, a port that would collide), with a "did you mean" where one is near
    3    NO_CONNECTION  no link: no heartbeat within --timeout, the vehicle went silent
    4    DENIED         the vehicle refused (COMMAND_ACK / MISSION_ACK not accepted, a value out of range)
    5    TIMEOUT        accepted, but not done in the time allowed, or a request unanswered
    6    BAD_FILE       a file that cannot be read or parsed (mission, parameters, log, key): nothing sent
    130  INTERRUPTED    Ctrl-C (SIGINT)
    143  TERMINATED     SIGTERM

A one-line reason goes to stderr with every non-zero code.
"""

from __future__ import annotations

import difflib
import enum


class ExitCode(enum.IntEnum):
    OK = 0
    FAILED = 1
    BAD_ARGS = 2
    NO_CONNECTION = 3
    DENIED = 4
    TIMEOUT = 5
    BAD_FILE = 6
    INTERRUPTED = 130
    TERMINATED = 143


def nearest_names(name: str, known, n: int = 3) -> list[str]:
    """The known names nearest to `name` (case-insensitive), best first; [] when none is near."""
    by_upper = {str(k).upper(): str(k) for k in known}
    return [by_upper[k] for k in difflib.get_close_matches(name.upper(), list(by_upper), n=n, cutoff=0.6)]


def did_you_mean(name: str, known, n: int = 3) -> str:
    """' (did you mean A or B?)' for the known names nearest to `name`, or ''."""
    near = nearest_names(name, known, n)
    return " (did you mean " + " or ".join(near) + "?)" if near else ""
