"""Hydra's side of dqnrepro's plugins: each installed plugin's conf/ folder joins the config search path
(after dqnrepro's own), so its options are chosen like the project's (``dqnrepro.plugins``)."""
