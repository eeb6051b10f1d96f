"""Benchmark campaigns: trials of problems x algorithms (``rearrange bench``), their
results as JSON lines that survive interruption, and the report (``rearrange report``)
shaped like the paper's Tables II and III and Figures 2 and 3."""
