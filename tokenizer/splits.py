"""The dataset's split names, in the order the index reports them.

Defined here, in the lowest package that both the writer of the splits (`pipeline.index`, the
`splits` table) and their reader (`train.data`) stand on: neither may import the other.
"""

SPLITS = ("pretrain", "finetune", "val", "test")
