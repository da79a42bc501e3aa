"""Monte-Carlo sweeps: specs, seeded sampling, chunks, execution (local or Dask), aggregation.

``flightcore sweep SPEC.toml`` (``tools/sweep_cli.py``) puts these together::

    spec = load_spec("paper-pm10")                # sitl.sweep.spec
    flights = sample_flights(spec)                # sitl.sweep.sample
    chunks = make_chunks(flights, ...)            # sitl.sweep.chunks
    results = execute(chunks, workers=2)          # sitl.sweep.execute
    summaries = summarize(results, ...)           # sitl.sweep.aggregate
"""
