"""Ablation grids of walkbench on Ray Tune: studies as data (``studies``), the runner
(``tune``), the tidy export (``export``) and the CLI (``python -m ablations``)."""
