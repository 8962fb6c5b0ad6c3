"""A borrowed 1-D view for the compiled loop: pointer and length, no reference count.

``view(a, start, stop)`` is ``a[start:stop]`` without the bounds normalisation
and the atomic reference counting of a numba slice, which cost more than the
kernels themselves. The view is valid while ``a`` is, which in the loop is
always; it must never escape the loop. ``stack_array(n)`` is the specialized
loop's working copy of a block's state, parameters or the signals: memory on the
loop's own stack frame, copied in at entry and back at exit.
"""

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array


@intrinsic
def view(typingctx, array, start, stop):
    result = types.Array(array.dtype, 1, "C")
    sig = result(array, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        source = make_array(signature.args[0])(context, builder, args[0])
        length = builder.sub(args[2], args[1])
        data = cgutils.gep_inbounds(builder, source.data, args[1])
        out = make_array(result)(context, builder)
        itemsize = context.get_constant(types.intp, context.get_abi_sizeof(context.get_data_type(array.dtype)))
        populate_array(out, data=data, shape=[length], strides=[itemsize], itemsize=itemsize, meminfo=None)
        return out._getvalue()

    return sig, codegen


@intrinsic
def stack_array(typingctx, size):
    """A float64 array of ``size`` (an integer literal) values on the loop's stack frame, uninitialised.

    Its memory lives as long as the function that calls it (``alloca`` in the entry
    block), so LLVM knows it aliases nothing else and can keep its values in registers.
    """
    if not isinstance(size, types.IntegerLiteral):
        return None
    n = max(int(size.literal_value), 1)
    result = types.Array(types.float64, 1, "C")
    sig = result(size)

    def codegen(context, builder, signature, args):
        element = context.get_data_type(types.float64)
        block = cgutils.alloca_once(builder, ir.ArrayType(element, n))
        out = make_array(result)(context, builder)
        itemsize = context.get_constant(types.intp, context.get_abi_sizeof(element))
        populate_array(out, data=builder.bitcast(block, element.as_pointer()),
                       shape=[context.get_constant(types.intp, int(size.literal_value))], strides=[itemsize],
                       itemsize=itemsize, meminfo=None)
        return out._getvalue()

    return sig, codegen
