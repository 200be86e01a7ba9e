"""deep-irl: Deep Maximum-Entropy Inverse Reinforcement Learning for mobile navigation.

Data flows mdp -> planning -> rewards -> data -> training -> evaluation -> export.
"""

__version__ = "0.1.0"
