<?xml version="1.0"?>
<package format="2">
  <name>rearrange_drake</name>
  <version>0.1.0</version>
  <description>Models for rearrange_drake's Drake station: the table (blocks are generated per
    problem by rearrange_drake.block_models; the arm by rearrange_drake.arm_model). Refer to
    files here as package://rearrange_drake/FILE.</description>
  <maintainer email="rearrange-drake@example.invalid">rearrange-drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
