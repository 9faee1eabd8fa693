<?xml version='1.0' encoding='UTF-8'?>
<connections>
  <connection from="E3_0" to="E3_1" fromLane="0" toLane="0" />
  <connection from="S3_0" to="S3_1" fromLane="0" toLane="0" />
</connections>
