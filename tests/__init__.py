"""The test suite. Its folders mirror biped_opt/ (tests/sim/test_simulator.py tests
biped_opt/sim/simulator.py; the commands' and the top-level modules' tests sit here, docs/ checks
the pages against the code). A package, so that pytest puts the checkout on sys.path and every
module, in whichever folder, imports the shared helpers one way: `from tests.rollouts import
SHORT`."""
