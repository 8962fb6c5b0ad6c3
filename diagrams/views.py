"""A borrowed 1-D view for the compiled loop: pointer and length, no reference count.

``view(a, start, stop)`` is ``a[start:stop]`` without the bounds normalisation
and the atomic reference counting of a numba slice, which cost more than the
kernels themselves. The view is valid while ``a`` is, which in the loop is
always; it must never escape the loop.
"""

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
