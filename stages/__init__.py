"""The pipeline's stages: thin entry points over dsq, one per dvc.yaml stage (python -m stages.<name>)."""
