"""Generated gRPC stubs (python/tools/gen_proto.py). Use the rlgp package instead."""
