"""V-MPO (Song et al. 2019) as used in thesis 003 §2.2 and §4.5 (sample-efficient variant)."""
