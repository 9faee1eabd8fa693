<edges>
  <edge id="in0" from="a0" to="C" numLanes="1" speed="13.89"/>
  <edge id="out0" from="C" to="a0" numLanes="1" speed="13.89"/>
  <edge id="in1" from="a1" to="C" numLanes="1" speed="13.89"/>
  <edge id="out1" from="C" to="a1" numLanes="1" speed="13.89"/>
  <edge id="in2" from="a2" to="C" numLanes="1" speed="13.89"/>
  <edge id="out2" from="C" to="a2" numLanes="1" speed="13.89"/>
  <edge id="in3" from="a3" to="C" numLanes="1" speed="13.89"/>
  <edge id="out3" from="C" to="a3" numLanes="1" speed="13.89"/>
  <edge id="in4" from="a4" to="C" numLanes="1" speed="13.89"/>
  <edge id="out4" from="C" to="a4" numLanes="1" speed="13.89"/>
</edges>
