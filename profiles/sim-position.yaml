# The paper's position-controlled procedure: no force feedback on the uneven, deforming skin.
extends: sim-base.yaml
name: sim-position
stages:
  controller: {plugin: position}
