"""Writes the FR3 as MuJoCo compiles it offline, for franka-sim (FR3_MJCF).

franka-sim's default model is downloaded at run time; this one is its own
URDF (the wheel's franka_sim/models/fr3.urdf, which is also what it serves
as the robot's model) without the visual and collision elements, whose
meshes the wheel does not ship. Run with franka-sim's Python:

    python fr3_mjcf.py OUT.xml
"""

import os
import re
import sys
import tempfile
import xml.etree.ElementTree as ET

import franka_sim
import mujoco


#: The motors' reflected inertia added to each arm joint (kg·m²).
ARMATURE = 0.1


def main(out: str) -> None:
    src = os.path.join(os.path.dirname(franka_sim.__file__), "models", "fr3.urdf")
    tree = ET.parse(src)
    root = tree.getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for e in list(link.findall(tag)):
                link.remove(e)
    mj = ET.Element("mujoco")
    ET.SubElement(mj, "compiler", {"fusestatic": "false"})
    root.insert(0, mj)
    with tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False) as f:
        tree.write(f, encoding="unicode")
        tmp = f.name
    try:
        model = mujoco.MjModel.from_xml_path(tmp)
        mujoco.mj_saveLastXML(out, model)
    finally:
        os.unlink(tmp)
    # The motors' reflected inertia, which the URDF leaves out: without it
    # the wrist's joints are a few grams at 1 ms steps and franka-sim's own
    # position servo (what holds the arm between motions) spins joint 7 at
    # 40 rad/s. 0.1 kg·m², as MuJoCo Menagerie's FR3 has it.
    with open(out) as f:
        xml = f.read()
    xml = re.sub(r'<joint name="(joint[1-7])"', rf'<joint name="\1" armature="{ARMATURE}"', xml)
    with open(out, "w") as f:
        f.write(xml)
    model = mujoco.MjModel.from_xml_path(out)
    print(f"{out}: {model.njnt} joints (armature {model.dof_armature.tolist()}), {model.nbody} bodies (from {src})")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: fr3_mjcf.py OUT.xml")
    main(sys.argv[1])
