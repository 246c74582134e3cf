"""forge-benchmark: the paper's three tables (and System 2's planner table) on ToolHit, trained and
evaluated by LeRobot's own lerobot-train / forge-train and lerobot-eval.

    spec.py     the tables, their methods and runs as data (flags, datasets, the paper's numbers)
    runner.py   datasets, training and evaluation, resumable
    results.py  success cells, rates, tests, the hypotheses H1-H4
    curves.py   learning curves and their verdict
    planner.py  the planner table (System 2 vs copying x_t), from planner_metric.py
    report.py   docs/benchmark.md and the figures, from the results JSON (plots.py draws)
    cli.py      the forge-benchmark command
"""
