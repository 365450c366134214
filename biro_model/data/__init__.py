"""Demo datasets: the schema (what a file records, what must match to merge), the writer and reader
(io), merge with alignment checks, the training loader, the recorder that runs any controller into
a file, and a synthetic dataset for benches and tests."""
