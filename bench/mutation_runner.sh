#!/bin/sh
# mutmut 2 counts only exit code 1 as "the tests failed": a mutant that breaks the import (pytest
# exits 2, errors while collecting) would count as surviving. Any failure is a kill.
"$@" || exit 1
