"""Getting Language-Table data into LeRobotDataset v3: RLDS conversion and oracle collection."""
