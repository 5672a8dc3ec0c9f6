"""The benchmark machinery: runs by name, metrics, reports, figures, recordings, baseline.

`registry` turns controller specs into controllers; `runs` describes runs
(`RunConfig`) and executes them in parallel processes (`executors`); `metrics` computes
Table II and the other tracking metrics; `report`, `plots`, `recording` and `outputs`
turn runs into tables, figures, Rerun recordings and result files; `viewing` shows saved
recordings in the native viewer or a browser; `baseline` is the regression check CI runs.
"""
