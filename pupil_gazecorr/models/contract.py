"""The ONNX model contract shared by ``training`` (which writes) and :mod:`.loading` (which reads).

CorNN: input (N, 6) float32 = (n_x, n_y, n_z, θ', φ', d') → output (N, 3) = (θ, φ, d).
CalNN: input (N, 6) float32 = (n_x, n_y, n_z, θ_t, φ_t, d_t) → output (N, 3) = (θ', φ', d').
Angles in radians, distances in mm, the normal a unit vector from the screen toward the
camera, all in the scene-camera frame. Normalisation lives inside the graph.
"""

INPUT_NAME = "input"
OUTPUT_NAME = "output"
CONTRACT_VERSION = "1"
KINDS = ("cornn", "calnn")
INPUT_ORDER = "n_x,n_y,n_z,theta,phi,d"
OUTPUT_ORDER = "theta,phi,d"
UNITS = "rad,rad,mm"

#: Metadata keys (onnx metadata_props) every model must carry.
META_KIND = "gazecorr.kind"                # "cornn" | "calnn"
META_CONTRACT = "gazecorr.contract"        # CONTRACT_VERSION
META_MODEL_VERSION = "gazecorr.model_version"
META_INPUT_ORDER = "gazecorr.input_order"  # INPUT_ORDER
META_OUTPUT_ORDER = "gazecorr.output_order"
META_UNITS = "gazecorr.units"              # UNITS
# JSON: {"source": "simulated"|"robot", "device", "protocol", "dataset_sha256", "n_fixations", ...}
META_TRAINED_ON = "gazecorr.trained_on"
META_EVALUATION = "gazecorr.evaluation"    # JSON: what it was evaluated on, with numbers
# JSON [θ, φ]: the training wearer's Eq. 1–2 offset
META_TRAINING_OFFSET = "gazecorr.training_offset_rad"
META_ARCH = "gazecorr.architecture"        # JSON: preset name, layers, units, ...
REQUIRED_META = (META_KIND, META_CONTRACT, META_INPUT_ORDER, META_OUTPUT_ORDER, META_UNITS,
                 META_TRAINED_ON)
