"""ToolHit episodes -> LeRobotDataset v3 (installed as `forge_datasets`)."""
