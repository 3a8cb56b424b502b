"""Expert data: the BiRRT ``expert``, demonstrations and their collection (``collect``), and the
zarr ``dataset`` layout every consumer reads."""
