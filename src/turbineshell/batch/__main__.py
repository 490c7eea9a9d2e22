"""``python -m turbineshell.batch``: regenerate :mod:`turbineshell.batch._products`."""

from pathlib import Path

from .codegen import generated_products

Path(__file__).with_name("_products.py").write_text(generated_products())
