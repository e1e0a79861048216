"""Datasets: on-disk format, writer/reader, TuSimple import/export and collection workers."""
