"""A base for the tests' one-kernel blocks: a class names its ``output`` kernel and its port widths."""

from palpate.blocks import Block


class KernelBlock(Block):
    """A block with no parameters whose ports are the class's ``INPUTS`` and ``OUTPUTS`` (name -> width)."""

    INPUTS = {"u": 1}
    OUTPUTS = {"y": 1}

    def __init__(self):
        super().__init__()
        for name, width in self.INPUTS.items():
            self.declare_input(name, width)
        for name, width in self.OUTPUTS.items():
            self.declare_output(name, width)
