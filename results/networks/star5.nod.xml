<nodes>
  <node id="C" x="0" y="0" type="priority"/>
  <node id="a0" x="80.0" y="0.0" type="dead_end"/>
  <node id="a1" x="20.7" y="77.3" type="dead_end"/>
  <node id="a2" x="-69.3" y="40.0" type="dead_end"/>
  <node id="a3" x="-65.5" y="-45.9" type="dead_end"/>
  <node id="a4" x="27.4" y="-75.2" type="dead_end"/>
</nodes>
