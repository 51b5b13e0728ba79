"""Trial logs: MCAP (the record the analysis reads) and Rerun recordings (for viewing).

Reader API for the analysis: `study.logs.mcap_log.read_trial`, `iter_trial_logs`, `read_questionnaires`.
"""
