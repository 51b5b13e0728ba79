"""The shipped study protocols (`user_study.toml`, `ablation.toml`; keys in README.md here).

Not code: this file makes the folder a package, so that a regular (non-editable) install puts the
protocols beside `study/`, where `ilsa-study demo` and `ilsa-study ablation` look for them
(`study.pipeline.PROTOCOLS_DIR`).
"""
