# The full result of one MS-CNN inference on one hand frame.

# stamp: the stamp of the hand frame the inference was made on (not the publish time).
std_msgs/Header header

# Name of the hand frame layout the models were run with, e.g. "allegro-uskin".
string layout

# Identifiers of the models in use (from their safetensors metadata); empty when the
# corresponding model is not loaded.
string object_model_id
string properties_model_id

# Object recognition: one probability per object class, in the model's label order
# (object_probabilities[i] belongs to object_labels[i]; softmax, they sum to 1).
# Both are empty when no object model is loaded.
string[] object_labels
float32[] object_probabilities

# Index into object_labels of the most probable object, -1 when no object model is loaded.
int32 object_class

# Probability of object_class (0 when no object model is loaded).
float32 object_confidence

# Object properties, in the fixed order heaviness_low, heaviness_medium, heaviness_high,
# softness_low, softness_medium, softness_high, slipperiness_low, slipperiness_medium,
# slipperiness_high. property_probabilities[i] (a score in [0, 1]) belongs to
# property_labels[i]. These are the model's nine outputs, as they are: nine independent
# sigmoids, whose three of a property need not sum to 1 (two levels can both be likely), or,
# for a model with a softmax per property (the model file's config.property_head), three
# scores per property that sum to 1.
# Both are empty when no properties model is loaded. property_probabilities (and
# property_levels and property_confidences below) are also empty on a frame the properties
# model does not answer: a grasp-relative model (its file's `input`) answers only frames of a
# grasp 1.8 s or more after it began by default (parameter properties_answer_after_s), with
# the mean of its logits over the grasp's answered frames so far, as probabilities
# (properties_estimate; docs/layout.md, docs/ros.md).
string[] property_labels
float32[] property_probabilities

# One answer per property: property_names is heaviness, softness, slipperiness;
# property_levels[i] (low, medium or high) is the level of property_names[i], the argmax of
# its three property_probabilities (the lower level on a tie); property_confidences[i] is
# that probability divided by the sum of the property's three (in [1/3, 1]; 1/3 each, level
# low, when all three are 0). All three are empty when no properties model is loaded.
string[] property_names
string[] property_levels
float32[] property_confidences

# Measured latency in nanoseconds from receiving the tactile message to publishing this one.
uint64 receive_to_publish_ns
