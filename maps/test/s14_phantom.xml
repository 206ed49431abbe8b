<rts.PhysicalGameState width="7" height="7">
  <terrain>0000000000000000000000000000000000000000000000000</terrain>
  <players>
    <rts.Player ID="0" resources="5"/>
    <rts.Player ID="1" resources="5"/>
  </players>
  <units>
    <rts.units.Unit type="Worker" ID="1" player="0" x="0" y="2" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="2" player="0" x="6" y="2" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Base" ID="3" player="0" x="1" y="5" resources="0" hitpoints="10"/>
    <rts.units.Unit type="Worker" ID="4" player="0" x="3" y="5" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="5" player="1" x="6" y="6" resources="0" hitpoints="1"/>
  </units>
</rts.PhysicalGameState>
