"""Pass and churn rate predictors: the paper's baseline and extended, and the Bayesian model."""
