"""Analysis: generic Floquet tools, the biped's period map, Pareto fronts and the map's tables."""
