"""Export a trained FNN for the robot: one C header + source pair, an ONNX model, or readable YAML.

One module per concern: ``model_info`` (what every format says about a model), ``tracing`` (the behaviour
FNN as an expression graph), ``c_code``, ``onnx_graph`` and ``readable`` (the three formats), ``writer``
(files) and ``toolchain`` (compiling the C to check it).

All three kinds of FNN export (``load_fnn`` in ``ugv_avoid.controllers`` reads any checkpoint):

* :class:`~fnn_torch.fnn.FuzzyNeuralNetwork`, the paper's FNN (Eqs. 8-13, 160 rules, shared or per-rule
  consequents). The C holds the parameters and the 160-rule table as const data and evaluates them with
  loops; the ONNX graph gathers the 160 firing strengths from the 15 memberships. Both are written here
  from the equations (they are short and classic), and the tests hold them to the torch module.
* :class:`~fnn_torch.grid_fnn.GridFNN`, the grown FNN (the shipped ``fnn``: 3 sets per distance, 9 bearing
  sets round the circle, 2187 per-rule singletons). The C holds the 3^5 x 5 (or x 9) singletons as const data
  and sums over the combinations that fire; the ONNX gathers all 3^5 strengths. Written from the equations like the paper's FNN. A model on
  the obstacle memory (``observation="memory"``) takes the memory's d1..d5; ``input_descriptions`` says so
  in every format, and export-fnn puts the memory's C port (``ugv_gym.obstacle_memory_c``) beside it.
* :class:`~fnn_torch.behaviour.BehaviourFusionFNN`, the behaviour-fusion FNN, whose rules are data. Its C
  and ONNX are *traced* from the model's own evaluation function: ``BehaviourFusionFNN._evaluate`` runs once
  on symbolic tensors (``tracing._Symbol``, a ``torch.Tensor`` subclass that records every operation through
  ``__torch_function__``), which yields a small expression graph of elementwise float operations; the C and
  the ONNX are both emitted from that graph. So the port cannot drift from the model: a new rule or set
  changes the graph, and an operation the exporter cannot write in plain C (``exp``, say) stops the export
  with its name. The traced graph is checked against ``forward`` before anything is written.

The C is C99 in float32, with no heap, no state except the behaviour FNN's steering memory, and no
library call: ``fabsf`` is its only function from ``<math.h>``, and compilers inline it. It is
deterministic: the same model gives the same bytes (no dates, no paths; floats in the shortest decimal
that reads back as the same float32). Extra code that belongs on the robot with the controller (the
adaptive pair fusion of ``ugv_gym.fusion_c``, the obstacle memory of ``ugv_gym.obstacle_memory_c``) joins
the same pair as :class:`CSection`; the memory's section needs libm (``CSection.libraries``, in the banner).

Inputs everywhere: ``d1..d5`` [cm] (left -90 deg, left-front -45, front 0, right-front +45, right +90 deg;
the fused readings, or for a memory model the nearest obstacle per sector),
then ``theta`` [deg] (bearing of the goal, negative = left), then for the behaviour FNN its steering memory
``m`` [deg] (an exponential average of its recent deflections, its one state). Output: the deflection ``TG``
[deg], negative = turn left.
"""

from fnn_torch.export.c_code import CExport, CSection, c_float, export_c
from fnn_torch.export.model_info import (FORMAT, INPUT_DESCRIPTIONS, has_memory, input_count, input_descriptions,
                                         model_fingerprint, reads_obstacle_memory)
from fnn_torch.export.onnx_graph import ONNX_OPSET, export_onnx
from fnn_torch.export.readable import export_yaml
from fnn_torch.export.toolchain import STRICT_C_FLAGS, compile_c, find_c_compiler, undefined_symbols
from fnn_torch.export.writer import EXPORT_FORMATS, output_paths, write_export

__all__ = [
    "CExport", "CSection", "EXPORT_FORMATS", "FORMAT", "INPUT_DESCRIPTIONS", "ONNX_OPSET", "STRICT_C_FLAGS", "c_float",
    "compile_c", "export_c", "export_onnx", "export_yaml", "find_c_compiler", "has_memory", "input_count",
    "input_descriptions", "model_fingerprint", "output_paths", "reads_obstacle_memory", "undefined_symbols",
    "write_export",
]
