"""Caps that a config and the artifacts it produces share (a leaf module: the settings, and so ``flexid --help``,
import it without the artifact models of :mod:`flexid.documents`, 12 ms of pydantic class building)."""

#: most samples of the tuning horizon (horizon / Ts); the paper's is 500 000, and evaluate simulates
#: every one of them on the model and the FD beam (``tune.horizon`` is checked against it)
MAX_HORIZON_SAMPLES = 5_000_000
