"""Benchmarks against peer controllers (optional extra: ``pip install 'cadc[bench]'``)."""
