"""ARX identification (eq. 8-12): regressors, recursive least squares, order selection, validation."""

#: the estimation part must hold at least this many regressor rows per parameter (here, so that
#: ingest checks a record's length without importing the identification code)
ROWS_PER_PARAMETER = 10
