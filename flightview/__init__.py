"""Flights you can look at: one self-contained interactive HTML page from SPEC §10 flight logs.

`series` holds the pure array functions (downsampling, gaps, mode runs, waypoints), `payload`
turns logs into the page's data, `page` writes the page with its assets inlined (no network).
"""
