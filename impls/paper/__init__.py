"""The paper's own numbers, kept as data: Tables 1, 3, 4, 5 and 6 as CSV files (extracted from
its text by ``reports/paper/extract_tables.py``) and ``gp_claims.json`` (the GP experiments'
claims). Shipped in the wheel; read them through :mod:`impls.resources` (``paper_file``)."""
