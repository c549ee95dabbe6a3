"""biped_opt: batched MJX simulation and search for the Iida-Rummel-Seyfarth compliant biped."""
