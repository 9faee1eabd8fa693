<?xml version='1.0' encoding='UTF-8'?>
<connections>
  <connection from="E7_0" to="E7_1" fromLane="0" toLane="0" />
  <connection from="E7_0" to="S6_2" fromLane="0" toLane="0" />
  <connection from="E7_1" to="E7_2" fromLane="0" toLane="0" />
  <connection from="E7_1" to="N7_1" fromLane="0" toLane="0" />
  <connection from="N7_0" to="E7_2" fromLane="0" toLane="0" />
  <connection from="N7_0" to="N7_1" fromLane="0" toLane="0" />
  <connection from="N7_1" to="N7_2" fromLane="0" toLane="0" />
  <connection from="N7_1" to="W6_1" fromLane="0" toLane="0" />
  <connection from="S6_0" to="S6_1" fromLane="0" toLane="0" />
  <connection from="S6_0" to="W6_2" fromLane="0" toLane="0" />
  <connection from="S6_1" to="E7_1" fromLane="0" toLane="0" />
  <connection from="S6_1" to="S6_2" fromLane="0" toLane="0" />
  <connection from="W6_0" to="N7_2" fromLane="0" toLane="0" />
  <connection from="W6_0" to="W6_1" fromLane="0" toLane="0" />
  <connection from="W6_1" to="S6_1" fromLane="0" toLane="0" />
  <connection from="W6_1" to="W6_2" fromLane="0" toLane="0" />
</connections>
