<?xml version="1.0"?>
<package format="2">
  <name>robust_dexterity_models</name>
  <version>0.1.0</version>
  <description>Model files of robust-dexterity: the planar two-finger hand, its object, and helpers.</description>
  <maintainer email="maintainers@robust-dexterity.invalid">robust-dexterity maintainers</maintainer>
  <license>BSD-3-Clause</license>
</package>
