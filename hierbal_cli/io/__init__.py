"""Outputs: files written atomically and all or nothing, time series, figures, Rerun recordings
(to files and streamed to viewers) and their screenshots, the experiments' report."""

import os

# Rerun's own log lines (its Rust logger, set up when ``rerun`` is first imported, always from this
# package) would repeat in their own format the failures hierbal reports as one ``Error:`` line
# (a recording file that cannot be written, a viewer that is gone): off unless RUST_LOG asks.
os.environ.setdefault("RUST_LOG", "off")
