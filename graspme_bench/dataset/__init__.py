"""Dataset files: PNG encoding, the writer (scene files, COCO, Parquet index) and the reader."""
