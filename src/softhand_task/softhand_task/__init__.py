"""Pick-from-shelf state machine, task node and scripted startup of the softhand graph."""
