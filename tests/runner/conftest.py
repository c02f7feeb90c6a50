"""Runner tests: the tally of injected faults in the terminal summary (``fault_log``)."""

from __future__ import annotations

import fault_log


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    lines = fault_log.lines()
    if lines:
        terminalreporter.write_sep("=", "faults injected by the runner tests")
        for line in lines:
            terminalreporter.write_line(line)
