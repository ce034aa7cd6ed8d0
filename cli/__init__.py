"""The `granwarp` command line (installed as the package granwarp.cli)."""
