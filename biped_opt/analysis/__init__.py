"""Analysis: generic Floquet tools, the biped's period map, Pareto fronts and the MAP-Elites archive."""
