"""Reading and writing ctem's files: recordings (HDF5), label PNGs, JSON with schemas, collection layout."""
