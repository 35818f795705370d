"""MAVLink log analysis: fast .tlog reader, metrics, plots and HTML reports (`ground log ...`).

- `reader.read_tlog(path)` -> `TlogData` (per-message numpy columns, `ReadStats` of what was skipped)
- `cache.read_cached(path, messages, columns)` -> (`TlogData` from the columnar sidecar cache, what it did)
- `systems.select_vehicle(tlog, sysid, compid)` -> (the vehicle's records, what else the log holds)
- `phases.phases_of(...)`: disarmed / on the ground / in the air / in contact
- `analyze.analyze_file(path)` / `analyze.analyze(tlog)` -> `Analysis` (`.to_dict()` for JSON)
- `plots.write_all(analysis, out_dir)`, `report.write_report(analysis, out_dir)`
- `cli.add_log_parser(subparsers)`, `cli.cmd_analyze/cmd_plot/cmd_report/cmd_cache_clear`
"""
