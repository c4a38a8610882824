"""The blast puzzle game: pymunk physics behind a Gymnasium interface, and the level ladder."""
