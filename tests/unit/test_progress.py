"""io/progress.py: the periodic lines a log shows in place of a bar, and the CLI's logging setup."""
import logging

import pytest

from drake_avic.io.progress import Progress, configure_logging

LOGGER = "drake_avic.test_progress"


def _lines(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == LOGGER]


def test_off_a_terminal_a_line_every_tenth_and_one_at_the_end(caplog):
    with caplog.at_level(logging.INFO, logger=LOGGER):
        with Progress(2.5, "press", bar=False, logger=logging.getLogger(LOGGER), unit="s",
                      stats="{n:.2f}/{total:.2f} s", min_s=0.0) as progress:
            for k in range(1, 101):
                progress.update_to(0.025 * k)
    lines = _lines(caplog)
    assert lines == [f"press: {10 * k:3d}% {0.25 * k:.2f}/2.50 s" for k in range(1, 11)]


def test_a_total_that_moves_earlier_ends_at_100_percent(caplog):
    with caplog.at_level(logging.INFO, logger=LOGGER):
        progress = Progress(10, "trial", bar=False, logger=logging.getLogger(LOGGER),
                            stats="{n}/{total}", min_s=0.0, every_fraction=0.5)
        progress.update_to(6)
        progress.set_total(8)                 # the re-timed plan ends earlier
        progress.update_to(8)                 # less than half of 8 since the last line: none
        progress.close()                      # but the end is always told
    assert _lines(caplog) == ["trial:  60% 6/10", "trial: 100% 8/8"]


def test_lines_come_at_most_once_per_min_s(caplog):
    with caplog.at_level(logging.INFO, logger=LOGGER):
        progress = Progress(10, "fast", bar=False, logger=logging.getLogger(LOGGER), min_s=3600.0)
        for n in range(1, 11):
            progress.update_to(n)             # every tenth, but all within the hour
        progress.close()
    lines = _lines(caplog)
    assert len(lines) == 1 and lines[0].startswith("fast: 100% 10/10 ["), lines


@pytest.fixture
def package_logger():
    """The `drake_avic` logger, put back as it was after the test."""
    logger = logging.getLogger("drake_avic")
    handlers, level = list(logger.handlers), logger.level
    yield logger
    logger.handlers[:], logger.level = handlers, level


@pytest.mark.parametrize("verbosity, shown", [(-1, ["drake-avic: warning: w"]),
                                              (0, ["i", "drake-avic: warning: w"]),
                                              (1, ["d", "i", "drake-avic: warning: w"])])
def test_the_cli_logging_levels(capsys, package_logger, verbosity, shown):
    configure_logging(verbosity)
    configure_logging(verbosity)              # again (main() runs twice in one process): one handler
    log = logging.getLogger("drake_avic.runner")
    log.debug("d")
    log.info("i")
    log.warning("w")
    captured = capsys.readouterr()
    assert captured.err.splitlines() == shown and captured.out == ""
