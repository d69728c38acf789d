def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long-running test (builds, subprocesses); deselect with -m 'not slow'")
    config.addinivalue_line("markers", "fuzz: generated hostile inputs (test_fuzz_inputs.py); run with -m fuzz")


def ros_domain(base: int) -> int:
    """The ROS_DOMAIN_ID a test uses: its base shifted by POLIBOT_TEST_DOMAIN_SHIFT (default 0), so up to ten
    checkouts can run their ROS tests at once on one machine (shifts 0-9; bases are 10 apart); kept within
    Fast DDS's 0-232 range."""
    import os
    return (base + int(os.environ.get("POLIBOT_TEST_DOMAIN_SHIFT", "0"))) % 233


def pytest_terminal_summary(terminalreporter):
    """The fuzz suite's cases by family and outcome, when it ran."""
    import sys
    fuzz = sys.modules.get("test_fuzz_inputs")
    if fuzz is not None and fuzz.OUTCOMES:
        terminalreporter.write_line(fuzz.tally())


def stop_node(proc, log_handle, log, tail: int = 3000):
    """SIGINT a node started by a test, SIGKILL it after 10 s; close and print the tail of its log.
    Returns its exit status (None when it had to be killed)."""
    import signal
    import subprocess
    proc.send_signal(signal.SIGINT)
    try:
        rc = proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = None
    log_handle.close()
    print(log.read_text()[-tail:])
    return rc
