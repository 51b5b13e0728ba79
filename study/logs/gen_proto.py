"""Regenerate `ilsa_study_pb2.py` from `ilsa_study.proto` (needs grpcio-tools, a dev-only tool).

    pip install --target /tmp/grpctools --no-deps grpcio-tools==1.71.0
    PYTHONPATH=/tmp/grpctools python -m study.logs.gen_proto

grpcio-tools 1.71 emits protobuf 5.29 gencode, which runs on every protobuf >= 5.29 (the same
floor as foxglove-schemas-protobuf); the generated file is committed so nobody needs protoc.
"""

from __future__ import annotations

from pathlib import Path


def main() -> None:
    from grpc_tools import protoc  # type: ignore[import-not-found]

    here = Path(__file__).parent
    rc = protoc.main(["protoc", f"-I{here}", f"--python_out={here}", str(here / "ilsa_study.proto")])
    if rc != 0:
        raise SystemExit(rc)


if __name__ == "__main__":
    main()
