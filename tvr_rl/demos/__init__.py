"""Demonstrations: scripted experts (and inexpert and failing variants), recording, on-disk format."""

from tvr_rl.demos.storage import (
    FORMAT_VERSION,
    demo_dirs,
    demo_success,
    load_demo,
    load_demo_meta,
    load_demos,
    load_demos_with_meta,
    record_demo,
    save_demo,
)

__all__ = [
    "FORMAT_VERSION",
    "demo_dirs",
    "demo_success",
    "load_demo",
    "load_demo_meta",
    "load_demos",
    "load_demos_with_meta",
    "record_demo",
    "save_demo",
]
