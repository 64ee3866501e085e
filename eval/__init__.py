"""DenseMapNet accuracy evaluation: dataset readers in their real layouts, metrics, ``dmn-eval``."""
