"""EfficientNet-CBAM cell classifier in plain torch: architecture as data, training, evaluation, inference.

Modules: `arch` (the stage table and compound scaling), `layers` (MBConv, SE, CBAM), `model` (the one
builder), `data` (image folders split by tray), `augment`, `train`, `evaluate`, `checkpoint`,
`inference` (the host's `CellClassifier`), `datasets` (building data sets from scenes and photographs).
Only `inference` is imported by the vision pipeline; torch is imported by the modules that need it.
"""
