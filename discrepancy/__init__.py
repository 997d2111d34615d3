"""Model discrepancy (SPEC §5, §11): what the simulator gets wrong on measured flights.

The nominal model is replayed against the logs; its residuals are shown against the
variables that reveal each candidate effect; every effect of the vocabulary is fitted
(closed-form equation error first, then output error over short open-loop windows) and
scored on data not used to fit it; the best is named — or `none` — with its held-out
gain, and the extended vehicle is written. Entry point: `discrepancy.analysis.analyse`.
"""
