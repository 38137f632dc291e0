# The paper's sparse baseline: 1 on success, else 0.
name: sparse
kind: sparse
