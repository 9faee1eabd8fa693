<?xml version='1.0' encoding='UTF-8'?>
<edges>
  <edge id="E7_0" from="E7_in" to="J7_6" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="E7_1" from="J7_6" to="J7_7" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="E7_2" from="J7_7" to="E7_out" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="W6_0" from="W6_in" to="J6_7" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="W6_1" from="J6_7" to="J6_6" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="W6_2" from="J6_6" to="W6_out" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="S6_0" from="S6_in" to="J6_6" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="S6_1" from="J6_6" to="J7_6" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="S6_2" from="J7_6" to="S6_out" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="N7_0" from="N7_in" to="J7_7" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="N7_1" from="J7_7" to="J6_7" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="N7_2" from="J6_7" to="N7_out" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
</edges>
