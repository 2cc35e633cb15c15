"""What the tests share: the consensus harness, spec strategies, the network-namespace lab, run checks."""
