"""Print the notebooks' browser run times at the end of the session (they go into the workshop guide)."""


def pytest_terminal_summary(terminalreporter):
    from .test_notebooks_in_browser import RUN_TIMES

    if not RUN_TIMES:
        return
    import os

    terminalreporter.section(f"notebook run times in JupyterLab ({os.cpu_count()} CPU cores)")
    total = 0.0
    for name, times in RUN_TIMES.items():
        total += times["run_all_s"]
        terminalreporter.write_line(
            f"{name:45s} run all {times['run_all_s']:6.1f} s   (kernel start {times['open_s']:.1f} s, "
            f"checks {times.get('checks_s', float('nan')):.1f} s, load average "
            f"{times['load_avg_1min_before_after'][0]:.1f} -> {times['load_avg_1min_before_after'][1]:.1f})"
        )
    terminalreporter.write_line(f"{'total':45s} run all {total:6.1f} s")
