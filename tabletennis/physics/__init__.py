"""The physics layer: constants, scene, arm, ball data, outcomes and the batched simulator."""
