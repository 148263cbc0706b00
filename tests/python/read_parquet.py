"""Independent check of an `exc export` dataset with DuckDB (pip install duckdb).

Usage: read_parquet.py DIR TABLE. Prints JSON: the rows of DIR/TABLE/machine=*/*.parquet
read as one Hive-partitioned dataset (the `machine` column comes from the folder names),
ordered by machine, run and the table's first time column.
"""

import json
import sys

import duckdb


def main(folder, table):
    order = {"cycles": "cycle", "events": "t_s", "series": "t_s"}[table]
    query = (
        f"SELECT * FROM read_parquet('{folder}/{table}/*/*.parquet', hive_partitioning = true) "
        f"ORDER BY machine, run, {order}"
    )
    result = duckdb.sql(query)
    names = result.columns
    rows = [dict(zip(names, row)) for row in result.fetchall()]
    print(json.dumps(rows))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
