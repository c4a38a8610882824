"""Player-population models: the exact type-grid model (JAX) and player-by-player simulations."""
