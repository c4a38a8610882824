"""Studies: cross-validated evaluation, forecasts of new levels and the paper's reproduction."""
