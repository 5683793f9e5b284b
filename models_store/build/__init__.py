"""Everything that makes a store: catalog, sensor, labeller, stages and the fitting of every model."""
