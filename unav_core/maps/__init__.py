"""Road maps: the city registry, road sources, the compiled RoadGraph and the dataset table."""
