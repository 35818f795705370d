#!/bin/sh
# A Python interpreter in a network namespace of its own, loopback up: how scripts/test.sh starts each
# pytest-xdist worker, so that the fixed ports the tests' processes use (sim link 4560+N, GCS 14550, zenoh
# 7447) never meet another worker's. Needs unshare(1) and ip(8) and the right to create a network namespace
# (root); scripts/test.sh checks that first. The interpreter is $AM_TEST_PYTHON (default python3).
exec unshare --net -- sh -c 'ip link set lo up && exec "$@"' netns-python "${AM_TEST_PYTHON:-python3}" "$@"
