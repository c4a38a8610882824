"""Study: the population model with observed difficulties solved from pass rates."""
