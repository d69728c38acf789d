def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long-running test (builds, subprocesses); deselect with -m 'not slow'")
