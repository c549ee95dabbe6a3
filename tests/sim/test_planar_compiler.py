"""The planar compiler: which MuJoCo models it refuses and why, and that its result is a static
constant."""
import mujoco
import pytest

from biped_opt.sim import planar_compiler
from tests.planar_trees import biped_model


@pytest.mark.parametrize("xml, message", [
    ('<worldbody><body><joint type="ball"/><geom size="0.1"/></body></worldbody>',
     "every joint must be a hinge or slide"),
    ('<worldbody><body><joint name="bad" axis="1 0 0"/><geom size="0.1"/></body></worldbody>',
     "joint 0 ('bad'): hinge axis"),
    ('<worldbody><body><joint type="slide" axis="0 1 0"/><geom size="0.1"/></body></worldbody>',
     "slide axis"),
    ('<worldbody><body name="b" euler="30 0 0"><joint axis="0 1 0"/><geom size="0.1"/></body>'
     '</worldbody>', "body 1 ('b'): quat"),
    ('<worldbody><body><joint axis="0 1 0"/><geom size="0.1"/><site name="a"/>'
     '<site name="b" pos="0 0 1"/><site name="c" pos="1 0 0"/></body></worldbody>'
     '<tendon><spatial><site site="a"/><site site="b"/><site site="c"/></spatial></tendon>',
     "tendon 0: only spatial tendons through exactly two sites"),
    ('<worldbody><body><joint name="j" axis="0 1 0"/><geom size="0.1"/></body></worldbody>'
     '<actuator><position joint="j" timeconst="0.1"/></actuator>', "actuator 0: only"),
    ('<option gravity="0 1 -9.81"/><worldbody><body><joint axis="0 1 0"/><geom size="0.1"/>'
     '</body></worldbody>', "gravity"),
])
def test_compile_refuses_non_planar_models(xml, message):
    m = mujoco.MjModel.from_xml_string(f"<mujoco>{xml}</mujoco>")
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        planar_compiler.compile_model(m)


def test_compiled_model_is_a_static_constant():
    m = biped_model()
    assert planar_compiler.compile_model(m) == planar_compiler.compile_model(m)
    assert hash(planar_compiler.compile_model(m)) == hash(planar_compiler.compile_model(m))
