<?xml version='1.0' encoding='UTF-8'?>
<edges>
  <edge id="E3_0" from="E3_in" to="J3_3" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="E3_1" from="J3_3" to="E3_out" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="S3_0" from="S3_in" to="J3_3" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
  <edge id="S3_1" from="J3_3" to="S3_out" numLanes="1" priority="1" speed="50.00" width="3.20" spreadType="center" />
</edges>
