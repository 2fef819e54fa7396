"""The replay's numeric options and their rules, for ``blfanbg replay`` (``--rate`` ...) and the replay node
(parameters ``rate`` ...): one line naming the option and its rule, before a message is read.

A NaN passes a ``<= 0`` test (``--rate nan`` hung, publishing nothing), so every rule is written as what must
hold, with ``math.isfinite`` first.
"""

from __future__ import annotations

import math
from typing import Mapping, Optional

# parameter name -> (rule as said, whether a value keeps it)
RULES = {
    "rate": ("a finite speed factor > 0", lambda v: math.isfinite(v) and v > 0),
    "clock": ("0 (no /clock of its own) or a finite rate > 0 Hz", lambda v: v == 0 or (math.isfinite(v) and v > 0)),
    "delay": ("a finite wait >= 0 s", lambda v: math.isfinite(v) and v >= 0),
    "wait_subscribers": ("a count >= 0", lambda v: v >= 0),
    "wait_acked": ("a finite wait >= 0 s", lambda v: math.isfinite(v) and v >= 0),
}

# ``blfanbg replay --clock`` given on the command line: a rate (leaving it out is what "no /clock of its own" is)
CLI_CLOCK_RULE = ("a finite rate > 0 Hz (leave --clock out for the bag's own /clock)",
                  lambda v: math.isfinite(v) and v > 0)

# the same options as ``blfanbg replay`` names them
CLI_NAMES = {"rate": "--rate", "clock": "--clock", "delay": "--delay", "wait_subscribers": "--wait-for-subscribers",
             "wait_acked": "--wait-for-all-acked"}


def replay_option_problem(values: Mapping[str, float], names: Mapping[str, str] = None,
                          rules: Mapping[str, tuple] = None) -> Optional[str]:
    """The first option of ``values`` (parameter name -> value) that breaks its rule (``rules`` over
    :data:`RULES`), as one line; None if none."""
    rules = {**RULES, **(rules or {})}
    for key, value in values.items():
        rule, holds = rules[key]
        if not holds(value):
            return f"{(names or {}).get(key, key)}: {value}, rule: {rule}"
    return None
